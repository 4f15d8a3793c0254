//! candump -L logs on any async reader or writer (files, pipes, stdio).

use std::ops::Range;

use tokio::io::{AsyncBufRead, AsyncBufReadExt, AsyncWrite, AsyncWriteExt, BufWriter};

use super::{BusError, FrameSink, FrameSource, Received};
use crate::candump::{CandumpError, LineFormatter, LogRecord, parse_line};
use crate::frame::{Frame, Timestamp};
use crate::spec::validate_interface;

/// Longest line a [`LogSource`] accepts. A classic candump line is under
/// 80 bytes and a CAN FD one under 200; the cap keeps a file without
/// newlines from growing the line buffer without bound.
pub const MAX_LOG_LINE: usize = 512;

/// Frames from candump -L lines on an [`AsyncBufRead`].
///
/// Blank lines are skipped silently. A malformed line is an error naming its
/// 1-based line number, or, with [`skip_malformed`](Self::skip_malformed),
/// is skipped and counted. The line buffer is reused: no allocation per line.
pub struct LogSource<R> {
    reader: R,
    line: Vec<u8>,
    line_number: u64,
    skip_malformed: bool,
    malformed: u64,
    last_malformed: Option<(u64, CandumpError)>,
    /// Read only lines of these interfaces (empty: all).
    interfaces: Vec<String>,
    other_interface: u64,
}

// By hand, so boxed readers/writers (which are not Debug) still print.
impl<R> std::fmt::Debug for LogSource<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogSource")
            .field("line_number", &self.line_number)
            .field("skip_malformed", &self.skip_malformed)
            .field("malformed", &self.malformed)
            .finish_non_exhaustive()
    }
}

impl<W: AsyncWrite> std::fmt::Debug for LogSink<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogSink")
            .field("interface", &self.formatter.interface())
            .finish_non_exhaustive()
    }
}

impl<R: AsyncBufRead + Unpin> LogSource<R> {
    /// Strict reader: the first malformed line is an error.
    pub fn new(reader: R) -> Self {
        Self {
            reader,
            line: Vec::with_capacity(128),
            line_number: 0,
            skip_malformed: false,
            malformed: 0,
            last_malformed: None,
            interfaces: Vec::new(),
            other_interface: 0,
        }
    }

    /// Reads only the lines whose interface column is one of `interfaces` (empty: every
    /// line); the others are skipped and counted ([`Self::other_interface_lines`]). A logger
    /// that recorded two buses in one file would otherwise mix them.
    pub fn only_interfaces(mut self, interfaces: Vec<String>) -> Self {
        self.interfaces = interfaces;
        self
    }

    /// Well-formed lines skipped for their interface so far.
    pub fn other_interface_lines(&self) -> u64 {
        self.other_interface
    }

    /// Skip and count malformed lines instead of failing on them.
    pub fn skip_malformed(mut self, skip: bool) -> Self {
        self.skip_malformed = skip;
        self
    }

    /// Lines read so far (the number of the last line read).
    pub fn line_number(&self) -> u64 {
        self.line_number
    }

    /// Malformed lines skipped so far.
    pub fn malformed_lines(&self) -> u64 {
        self.malformed
    }

    /// The last skipped line's number and reason, for logging.
    pub fn last_malformed(&self) -> Option<(u64, CandumpError)> {
        self.last_malformed
    }

    /// The next record with its interface name, `Ok(None)` at end of input.
    pub async fn next_record(&mut self) -> Result<Option<LogRecord<'_>>, BusError> {
        let Some((timestamp, frame, iface)) = self.next_parsed().await? else {
            return Ok(None);
        };
        let interface = self
            .line
            .get(iface)
            .and_then(|b| std::str::from_utf8(b).ok())
            .unwrap_or_default();
        Ok(Some(LogRecord {
            timestamp,
            interface,
            frame,
        }))
    }

    /// Give back the reader.
    pub fn into_inner(self) -> R {
        self.reader
    }

    /// Parse lines until one is good (or the input ends), returning the
    /// interface as a range into `self.line` so no borrow escapes the loop.
    async fn next_parsed(&mut self) -> Result<Option<(Timestamp, Frame, Range<usize>)>, BusError> {
        loop {
            let error = match self.read_line().await? {
                None => return Ok(None),
                Some(Err(too_long)) => too_long,
                Some(Ok(())) => match parse_line(&self.line) {
                    Ok(rec)
                        if !self.interfaces.is_empty()
                            && !self.interfaces.iter().any(|i| i == rec.interface) =>
                    {
                        self.other_interface += 1;
                        continue;
                    }
                    Ok(rec) => {
                        let start = (rec.interface.as_ptr() as usize)
                            .saturating_sub(self.line.as_ptr() as usize);
                        let iface = start..start + rec.interface.len();
                        return Ok(Some((rec.timestamp, rec.frame, iface)));
                    }
                    Err(CandumpError::Empty) => continue,
                    Err(e) => e,
                },
            };
            if !self.skip_malformed {
                return Err(BusError::Malformed {
                    line: self.line_number,
                    source: error,
                });
            }
            self.malformed += 1;
            self.last_malformed = Some((self.line_number, error));
        }
    }

    /// Read one line (without its `\n`) into `self.line`. `None` at end of
    /// input; `Some(Err)` for an over-long line, which is consumed whole.
    async fn read_line(&mut self) -> Result<Option<Result<(), CandumpError>>, BusError> {
        self.line.clear();
        let mut consumed_any = false;
        let mut too_long = false;
        loop {
            let available = self
                .reader
                .fill_buf()
                .await
                .map_err(|source| BusError::Io {
                    op: "read log",
                    source,
                })?;
            if available.is_empty() {
                if !consumed_any {
                    return Ok(None);
                }
                break;
            }
            let newline = available.iter().position(|&b| b == b'\n');
            let chunk_end = newline.unwrap_or(available.len());
            let chunk = available.get(..chunk_end).unwrap_or(&[]);
            if !too_long {
                if self.line.len() + chunk.len() > MAX_LOG_LINE {
                    too_long = true;
                    self.line.clear();
                } else {
                    self.line.extend_from_slice(chunk);
                }
            }
            let used = newline.map_or(available.len(), |i| i + 1);
            self.reader.consume(used);
            consumed_any = true;
            if newline.is_some() {
                break;
            }
        }
        self.line_number += 1;
        if too_long {
            return Ok(Some(Err(CandumpError::LineTooLong { max: MAX_LOG_LINE })));
        }
        Ok(Some(Ok(())))
    }
}

impl<R: AsyncBufRead + Unpin + Send> FrameSource for LogSource<R> {
    async fn recv(&mut self) -> Result<Option<Received>, BusError> {
        Ok(self
            .next_parsed()
            .await?
            .map(|(timestamp, frame, _)| Received { timestamp, frame }))
    }

    fn other_interface(&self) -> u64 {
        self.other_interface
    }
}

/// Frames written as candump -L lines to an [`AsyncWrite`], buffered.
///
/// Call [`flush`](FrameSink::flush) before dropping, or buffered lines are
/// lost. Lines are formatted into a reused buffer: no allocation per frame.
pub struct LogSink<W: AsyncWrite> {
    writer: BufWriter<W>,
    formatter: LineFormatter,
    line: Vec<u8>,
}

impl<W: AsyncWrite + Unpin> LogSink<W> {
    /// Lines name `interface` (validated like a Linux interface name, so
    /// canplayer can map it to a bus).
    pub fn new(writer: W, interface: &str) -> Result<Self, BusError> {
        validate_interface(interface)?;
        Ok(Self {
            writer: BufWriter::with_capacity(64 * 1024, writer),
            formatter: LineFormatter::new(interface),
            line: Vec::with_capacity(128),
        })
    }

    /// The interface name written on every line.
    pub fn interface(&self) -> &str {
        self.formatter.interface()
    }

    /// Flush and give back the writer.
    pub async fn into_inner(mut self) -> Result<W, BusError> {
        self.writer.flush().await.map_err(write_error)?;
        Ok(self.writer.into_inner())
    }
}

fn write_error(source: std::io::Error) -> BusError {
    BusError::Io {
        op: "write log",
        source,
    }
}

impl<W: AsyncWrite + Unpin + Send> FrameSink for LogSink<W> {
    async fn send(&mut self, timestamp: Timestamp, frame: &Frame) -> Result<(), BusError> {
        self.line.clear();
        self.formatter.format(&mut self.line, timestamp, frame);
        self.writer.write_all(&self.line).await.map_err(write_error)
    }

    async fn flush(&mut self) -> Result<(), BusError> {
        self.writer.flush().await.map_err(write_error)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::CanId;

    async fn drain<R: AsyncBufRead + Unpin + Send>(
        src: &mut LogSource<R>,
    ) -> Result<Vec<Received>, BusError> {
        let mut out = Vec::new();
        while let Some(r) = src.recv().await? {
            out.push(r);
        }
        Ok(out)
    }

    const LOG: &str = "(1718031234.567890) vcan0 1A0#0102030405060708\n\
                       \n\
                       (1718031234.577890) vcan0 1A0#01\n\
                       (1718031234.587890) vcan0 1A0#0Z\n\
                       garbage\n\
                       (1718031234.597890) vcan0 00000123#R";

    #[tokio::test]
    async fn lines_of_other_interfaces_are_skipped_and_counted() {
        let log = "(1.000000) can0 1A0#01\n(1.001000) can1 1A0#02\n(1.002000) can0 1A0#03\n";
        let mut src = LogSource::new(log.as_bytes()).only_interfaces(vec!["can0".into()]);
        let got: Vec<u8> = drain(&mut src)
            .await
            .unwrap()
            .iter()
            .map(|r| r.frame.data()[0])
            .collect();
        assert_eq!(got, [1, 3]);
        assert_eq!(src.other_interface_lines(), 1);
        // No filter: every line.
        let mut src = LogSource::new(log.as_bytes());
        assert_eq!(drain(&mut src).await.unwrap().len(), 3);
        assert_eq!(src.other_interface_lines(), 0);
    }

    #[tokio::test]
    async fn strict_mode_names_the_line() {
        let mut src = LogSource::new(LOG.as_bytes());
        assert!(src.recv().await.unwrap().is_some());
        assert!(src.recv().await.unwrap().is_some());
        match src.recv().await {
            Err(BusError::Malformed { line, source }) => {
                assert_eq!(line, 4);
                assert_eq!(source, CandumpError::DataNotHex);
            }
            other => panic!("{other:?}"),
        }
        // The reader can carry on past the bad line.
        assert!(matches!(
            src.recv().await,
            Err(BusError::Malformed {
                line: 5,
                source: CandumpError::MissingTimestamp
            })
        ));
        let last = src.recv().await.unwrap().unwrap();
        assert_eq!(
            last.frame,
            Frame::new_remote(CanId::extended(0x123).unwrap(), 0).unwrap()
        );
        assert_eq!(src.line_number(), 6);
        assert!(src.recv().await.unwrap().is_none());
    }

    #[tokio::test]
    async fn lenient_mode_skips_and_counts() {
        let mut src = LogSource::new(LOG.as_bytes()).skip_malformed(true);
        let frames = drain(&mut src).await.unwrap();
        assert_eq!(frames.len(), 3);
        assert_eq!(frames[0].timestamp.as_micros(), 1_718_031_234_567_890);
        assert_eq!(frames[1].frame, Frame::standard(0x1A0, &[1]).unwrap());
        assert_eq!(src.malformed_lines(), 2);
        assert_eq!(
            src.last_malformed(),
            Some((5, CandumpError::MissingTimestamp))
        );
    }

    #[tokio::test]
    async fn over_long_line_is_rejected_and_consumed() {
        let mut text = String::from("(1.000000) vcan0 123#01\n");
        text.push_str(&"A".repeat(10_000));
        text.push_str("\n(2.000000) can1 123#02\r\n");
        // A tiny buffer makes the long line arrive in many pieces.
        let reader = tokio::io::BufReader::with_capacity(16, text.as_bytes());
        let mut src = LogSource::new(reader);
        assert!(src.recv().await.unwrap().is_some());
        assert!(matches!(
            src.recv().await,
            Err(BusError::Malformed {
                line: 2,
                source: CandumpError::LineTooLong { max: MAX_LOG_LINE }
            })
        ));
        let rec = src.next_record().await.unwrap().unwrap();
        assert_eq!(rec.interface, "can1");
        assert_eq!(rec.frame, Frame::standard(0x123, &[2]).unwrap());
        assert!(src.recv().await.unwrap().is_none());
    }

    #[tokio::test]
    async fn sink_writes_candump_lines_that_read_back() {
        let frames = [
            (
                1_718_031_234_567_890,
                Frame::standard(0x1A0, &[1, 2, 3]).unwrap(),
            ),
            (1_718_031_234_577_890, Frame::extended(0x1234, &[]).unwrap()),
        ];
        let mut sink = LogSink::new(Vec::new(), "vcan0").unwrap();
        for (ts, f) in &frames {
            sink.send(Timestamp::from_micros(*ts), f).await.unwrap();
        }
        sink.flush().await.unwrap();
        let bytes = sink.into_inner().await.unwrap();
        assert_eq!(
            String::from_utf8(bytes.clone()).unwrap(),
            "(1718031234.567890) vcan0 1A0#010203\n(1718031234.577890) vcan0 00001234#\n"
        );
        let mut src = LogSource::new(bytes.as_slice());
        let back = drain(&mut src).await.unwrap();
        let want: Vec<Received> = frames
            .iter()
            .map(|(ts, frame)| Received {
                timestamp: Timestamp::from_micros(*ts),
                frame: *frame,
            })
            .collect();
        assert_eq!(back, want);
    }

    #[test]
    fn sink_rejects_a_bad_interface() {
        assert!(matches!(
            LogSink::new(Vec::new(), "two words"),
            Err(BusError::InvalidInterface(_))
        ));
    }
}
