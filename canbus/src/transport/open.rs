//! Open a source or sink from a [`BusSpec`].

use std::os::unix::fs::FileTypeExt;
use std::pin::Pin;

use tokio::io::{AsyncBufRead, AsyncWrite, BufReader};

use super::{BusError, CanBus, FrameSink, FrameSource, LogSink, LogSource, Received};
use crate::frame::{CanId, Frame, Timestamp};
use crate::spec::{BusSpec, LogPath};

/// A boxed log reader (file or stdin).
pub type DynBufRead = Pin<Box<dyn AsyncBufRead + Send>>;
/// A boxed log writer (file or stdout).
pub type DynWrite = Pin<Box<dyn AsyncWrite + Send>>;

/// How to open a source.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SourceOptions {
    /// SocketCAN: kernel filter for these ids only; `None` receives all.
    /// Ignored for logs (the consumer drops unknown ids itself).
    pub filter: Option<Vec<CanId>>,
    /// SocketCAN: also receive error frames, so they can be counted.
    pub receive_error_frames: bool,
    /// Logs: skip and count malformed lines instead of failing.
    pub skip_malformed: bool,
    /// Logs: read only lines of these interfaces (empty: all).
    pub interfaces: Vec<String>,
}

impl Default for SourceOptions {
    /// All ids, error frames on, strict log parsing.
    fn default() -> Self {
        Self {
            filter: None,
            receive_error_frames: true,
            skip_malformed: false,
            interfaces: Vec::new(),
        }
    }
}

/// How to open a sink.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SinkOptions {
    /// Logs: the interface name written on each line (e.g. `vcan0`).
    pub log_interface: String,
}

impl Default for SinkOptions {
    fn default() -> Self {
        Self {
            log_interface: "vcan0".to_owned(),
        }
    }
}

/// A source opened from a spec.
#[derive(Debug)]
pub enum BusSource {
    /// `can:IFACE`.
    Can(CanBus),
    /// `log:PATH` or `log:-`.
    Log(LogSource<DynBufRead>),
}

/// A sink opened from a spec.
#[derive(Debug)]
pub enum BusSink {
    /// `can:IFACE`.
    Can(CanBus),
    /// `log:PATH` or `log:-`.
    Log(LogSink<DynWrite>),
}

/// Open a source: a SocketCAN socket (filters and error mask set per
/// `options`) or a candump log on a file or stdin. Inside a tokio runtime.
pub async fn open_source(spec: &BusSpec, options: &SourceOptions) -> Result<BusSource, BusError> {
    match spec {
        BusSpec::Can(iface) => {
            let bus = CanBus::open(iface)?;
            if let Some(ids) = &options.filter {
                bus.set_filters(ids)?;
            }
            bus.set_receive_errors(options.receive_error_frames)?;
            Ok(BusSource::Can(bus))
        }
        BusSpec::Log(path) => {
            let reader: DynBufRead = match path {
                LogPath::Stdio => match stdin_pipe() {
                    Some(pipe) => Box::pin(BufReader::with_capacity(64 * 1024, pipe)),
                    None => Box::pin(BufReader::with_capacity(64 * 1024, tokio::io::stdin())),
                },
                LogPath::File(path) => {
                    let open_error = |source| BusError::OpenLog {
                        path: path.clone(),
                        source,
                    };
                    let is_fifo = std::fs::metadata(path)
                        .map_err(open_error)?
                        .file_type()
                        .is_fifo();
                    if is_fifo {
                        // A blocking open waits for the writer, as reading a FIFO with cat
                        // does; a non-blocking one would read end-of-input at once.
                        let owned = path.clone();
                        let file = tokio::task::spawn_blocking(move || std::fs::File::open(owned))
                            .await
                            .map_err(|join| open_error(std::io::Error::other(join)))?
                            .map_err(open_error)?;
                        let pipe = tokio::net::unix::pipe::Receiver::from_file(file)
                            .map_err(open_error)?;
                        Box::pin(BufReader::with_capacity(64 * 1024, pipe))
                    } else {
                        let file = tokio::fs::File::open(path).await.map_err(open_error)?;
                        Box::pin(BufReader::with_capacity(64 * 1024, file))
                    }
                }
            };
            Ok(BusSource::Log(
                LogSource::new(reader)
                    .skip_malformed(options.skip_malformed)
                    .only_interfaces(options.interfaces.clone()),
            ))
        }
    }
}

/// Stdin as an epoll-driven pipe reader when it is a pipe or FIFO (`candump -L vcan0 |
/// estimatord replay --input -`). tokio's own stdin reads on its blocking pool, which costs
/// two thread hand-offs per read: most of the daemon's CPU when frames arrive one cycle at a
/// time. `None` for a file or terminal, which keep that blocking reader.
fn stdin_pipe() -> Option<tokio::net::unix::pipe::Receiver> {
    use std::os::fd::AsFd;
    // A duplicate, so dropping the receiver never closes fd 0 under anyone else's feet.
    let fd = std::io::stdin().as_fd().try_clone_to_owned().ok()?;
    tokio::net::unix::pipe::Receiver::from_owned_fd(fd).ok()
}

/// Open a sink: a send-only SocketCAN socket (it receives nothing, so its
/// queue never fills) or a candump log on a file (created or truncated)
/// or stdout.
pub async fn open_sink(spec: &BusSpec, options: &SinkOptions) -> Result<BusSink, BusError> {
    match spec {
        BusSpec::Can(iface) => {
            let bus = CanBus::open(iface)?;
            bus.set_filters(&[])?;
            bus.set_receive_errors(false)?;
            Ok(BusSink::Can(bus))
        }
        BusSpec::Log(path) => {
            let writer: DynWrite = match path {
                LogPath::Stdio => Box::pin(tokio::io::stdout()),
                LogPath::File(path) => {
                    Box::pin(tokio::fs::File::create(path).await.map_err(|source| {
                        BusError::OpenLog {
                            path: path.clone(),
                            source,
                        }
                    })?)
                }
            };
            Ok(BusSink::Log(LogSink::new(writer, &options.log_interface)?))
        }
    }
}

impl FrameSource for BusSource {
    async fn recv(&mut self) -> Result<Option<Received>, BusError> {
        match self {
            Self::Can(bus) => bus.recv().await,
            Self::Log(log) => log.recv().await,
        }
    }

    fn rx_dropped(&self) -> u64 {
        match self {
            Self::Can(bus) => bus.rx_dropped(),
            Self::Log(_) => 0,
        }
    }

    fn other_interface(&self) -> u64 {
        match self {
            Self::Can(_) => 0,
            Self::Log(log) => log.other_interface_lines(),
        }
    }
}

impl FrameSink for BusSink {
    async fn send(&mut self, timestamp: Timestamp, frame: &Frame) -> Result<(), BusError> {
        match self {
            Self::Can(bus) => bus.send(timestamp, frame).await,
            Self::Log(log) => log.send(timestamp, frame).await,
        }
    }

    async fn flush(&mut self) -> Result<(), BusError> {
        match self {
            Self::Can(bus) => bus.flush().await,
            Self::Log(log) => log.flush().await,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn temp_path(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("canbus-{}-{name}", std::process::id()))
    }

    #[tokio::test]
    async fn a_fifo_is_read_once_its_writer_opens_until_it_closes() {
        let path = temp_path("frames.fifo");
        let made = std::process::Command::new("mkfifo")
            .arg(&path)
            .status()
            .unwrap();
        assert!(made.success(), "mkfifo failed");
        let spec: BusSpec = format!("log:{}", path.display()).parse().unwrap();
        let writer_path = path.clone();
        // The writer opens late: the reader must wait for it, not read end-of-input.
        let writer = std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(200));
            std::fs::write(
                writer_path,
                "(1.000001) vcan0 1A0#01\n(1.010001) vcan0 1A1#0203\n",
            )
            .unwrap();
        });
        let mut source = open_source(&spec, &SourceOptions::default()).await.unwrap();
        assert!(matches!(source, BusSource::Log(_)));
        let mut ids = Vec::new();
        while let Some(r) = source.recv().await.unwrap() {
            ids.push(r.frame.id());
        }
        writer.join().unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(ids, [0x1A0, 0x1A1]);
    }

    #[tokio::test]
    async fn log_file_round_trip_through_specs() {
        let path = temp_path("round-trip.log");
        let spec: BusSpec = format!("log:{}", path.display()).parse().unwrap();
        let options = SinkOptions {
            log_interface: "can1".into(),
        };
        let mut sink = open_sink(&spec, &options).await.unwrap();
        let frames: Vec<Frame> = (0..50u16)
            .map(|i| Frame::standard(i, &i.to_be_bytes()).unwrap())
            .collect();
        for (i, f) in frames.iter().enumerate() {
            sink.send(Timestamp::from_micros(1_000_000 * i as u64 + 7), f)
                .await
                .unwrap();
        }
        sink.flush().await.unwrap();
        drop(sink);

        let mut source = open_source(&spec, &SourceOptions::default()).await.unwrap();
        let mut back = Vec::new();
        while let Some(r) = source.recv().await.unwrap() {
            back.push(r.frame);
        }
        assert_eq!(back, frames);
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            text.starts_with("(0000000000.000007) can1 000#0000\n"),
            "{text}"
        );
        std::fs::remove_file(&path).unwrap();
    }

    #[tokio::test]
    async fn missing_log_is_a_typed_error() {
        let path = temp_path("does-not-exist.log");
        let spec = BusSpec::Log(LogPath::File(path.clone()));
        match open_source(&spec, &SourceOptions::default()).await {
            Err(BusError::OpenLog { path: p, source }) => {
                assert_eq!(p, path);
                assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
            }
            other => panic!("{other:?}"),
        }
    }

    #[tokio::test]
    async fn sink_interface_is_validated() {
        let spec = BusSpec::Log(LogPath::Stdio);
        let options = SinkOptions {
            log_interface: String::new(),
        };
        assert!(matches!(
            open_sink(&spec, &options).await,
            Err(BusError::InvalidInterface(_))
        ));
    }
}
