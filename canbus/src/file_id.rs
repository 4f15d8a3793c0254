//! Which regular file a path or a standard stream is, so a program can refuse to write over
//! its own input before it opens anything for writing.
//!
//! Creating a log truncates it. If that log is also the input (the same path, a symlink to
//! it, a hard link, or stdin redirected from it), the input is gone before the first frame
//! is read. Comparing the device and inode the kernel reports catches every such alias,
//! which comparing path strings does not.

use std::fs::{File, Metadata};
use std::os::fd::AsFd;
use std::os::unix::fs::MetadataExt;
use std::path::Path;

use crate::spec::{BusSpec, LogPath};

/// A regular file, as the kernel identifies it: its device and inode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FileId {
    dev: u64,
    ino: u64,
}

impl FileId {
    fn from_metadata(meta: &Metadata) -> Option<Self> {
        // Only a regular file is destroyed by truncation: two uses of one terminal, pipe or
        // `/dev/null` are harmless (and a pipe's two ends share an inode).
        meta.is_file().then(|| Self {
            dev: meta.dev(),
            ino: meta.ino(),
        })
    }

    /// The regular file `path` names, following symlinks; `None` for anything else,
    /// including a path that does not exist (yet): nothing there can be destroyed.
    pub fn of_path(path: &Path) -> Option<Self> {
        std::fs::metadata(path)
            .ok()
            .and_then(|m| Self::from_metadata(&m))
    }

    /// The regular file stdin reads, if it is redirected from one.
    pub fn of_stdin() -> Option<Self> {
        Self::of_fd(std::io::stdin().as_fd())
    }

    /// The regular file stdout writes, if it is redirected to one.
    pub fn of_stdout() -> Option<Self> {
        Self::of_fd(std::io::stdout().as_fd())
    }

    fn of_fd(fd: std::os::fd::BorrowedFd<'_>) -> Option<Self> {
        // fstat on a duplicate, so dropping the `File` never closes the stream itself.
        let file = File::from(fd.try_clone_to_owned().ok()?);
        file.metadata().ok().and_then(|m| Self::from_metadata(&m))
    }
}

impl LogPath {
    /// The regular file this log is read from (`-`: stdin).
    pub fn input_file_id(&self) -> Option<FileId> {
        match self {
            LogPath::File(path) => FileId::of_path(path),
            LogPath::Stdio => FileId::of_stdin(),
        }
    }

    /// The regular file this log is written to (`-`: stdout).
    pub fn output_file_id(&self) -> Option<FileId> {
        match self {
            LogPath::File(path) => FileId::of_path(path),
            LogPath::Stdio => FileId::of_stdout(),
        }
    }
}

impl BusSpec {
    /// The regular file this bus is read from; `None` for SocketCAN.
    pub fn input_file_id(&self) -> Option<FileId> {
        match self {
            BusSpec::Can(_) => None,
            BusSpec::Log(path) => path.input_file_id(),
        }
    }

    /// The regular file this bus is written to; `None` for SocketCAN.
    pub fn output_file_id(&self) -> Option<FileId> {
        match self {
            BusSpec::Can(_) => None,
            BusSpec::Log(path) => path.output_file_id(),
        }
    }
}

/// The first `(output, input)` pair, by index, that is one file. Entries that are `None`
/// (not a regular file) never match.
pub fn first_overlap(
    inputs: &[Option<FileId>],
    outputs: &[Option<FileId>],
) -> Option<(usize, usize)> {
    outputs.iter().enumerate().find_map(|(o, out)| {
        let out = (*out)?;
        inputs
            .iter()
            .position(|input| *input == Some(out))
            .map(|i| (o, i))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn temp_dir(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("canbus-file-id-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn aliases_of_one_file_are_one_file() {
        let dir = temp_dir("aliases");
        let log = dir.join("drive.log");
        std::fs::write(&log, "(1.000000) vcan0 1A0#01\n").unwrap();
        let symlink = dir.join("link.log");
        std::os::unix::fs::symlink(&log, &symlink).unwrap();
        let hard = dir.join("hard.log");
        std::fs::hard_link(&log, &hard).unwrap();
        let dotted = dir.join(".").join("drive.log");
        let other = dir.join("other.log");
        std::fs::write(&other, "").unwrap();

        let id = FileId::of_path(&log).unwrap();
        for alias in [&symlink, &hard, &dotted] {
            assert_eq!(FileId::of_path(alias), Some(id), "{}", alias.display());
        }
        assert_ne!(FileId::of_path(&other), Some(id));
        // Nothing to destroy where nothing exists yet, and no file identity for a device.
        assert_eq!(FileId::of_path(&dir.join("new.log")), None);
        assert_eq!(FileId::of_path(Path::new("/dev/null")), None);
        assert_eq!(FileId::of_path(&dir), None);

        let spec = |p: &Path| BusSpec::Log(LogPath::File(p.to_path_buf()));
        let inputs = [
            BusSpec::Can("vcan0".into()).input_file_id(),
            spec(&log).input_file_id(),
        ];
        assert_eq!(
            first_overlap(&inputs, &[spec(&other).output_file_id()]),
            None
        );
        assert_eq!(
            first_overlap(
                &inputs,
                &[
                    spec(&dir.join("new.log")).output_file_id(),
                    spec(&symlink).output_file_id()
                ]
            ),
            Some((1, 1))
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
