//! Bus specs from the command line and config: `can:IFACE`, `log:PATH`, `log:-`.

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

/// Longest Linux interface name (`IFNAMSIZ` - 1).
pub const MAX_INTERFACE_LEN: usize = 15;

/// Why an interface name is not one Linux would accept.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum InterfaceError {
    /// Empty name.
    #[error("interface name is empty")]
    Empty,
    /// Longer than 15 bytes.
    #[error("interface name is {len} bytes, Linux allows at most 15")]
    TooLong {
        /// Length found.
        len: usize,
    },
    /// `.`/`..`, or a byte Linux rejects (`/`, `:`, whitespace) or that
    /// would not survive a candump log (non-printable, non-ASCII).
    #[error("interface name may only hold printable ASCII other than '/' and ':'")]
    BadCharacter,
}

/// Check `name` the way the kernel's `dev_valid_name` does, restricted to
/// printable ASCII so it is also a valid candump interface field.
pub fn validate_interface(name: &str) -> Result<(), InterfaceError> {
    if name.is_empty() {
        return Err(InterfaceError::Empty);
    }
    if name.len() > MAX_INTERFACE_LEN {
        return Err(InterfaceError::TooLong { len: name.len() });
    }
    if name == "." || name == ".." {
        return Err(InterfaceError::BadCharacter);
    }
    if !name
        .bytes()
        .all(|b| b.is_ascii_graphic() && b != b'/' && b != b':')
    {
        return Err(InterfaceError::BadCharacter);
    }
    Ok(())
}

/// Where a candump log comes from or goes to.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum LogPath {
    /// A file.
    File(PathBuf),
    /// `-`: stdin for a source, stdout for a sink.
    Stdio,
}

/// A bus: a SocketCAN interface or a candump log.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum BusSpec {
    /// `can:IFACE`, e.g. `can:vcan0`. The name is validated.
    Can(String),
    /// `log:PATH` or `log:-`.
    Log(LogPath),
}

/// Why a bus spec did not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BusSpecError {
    /// No `scheme:` prefix.
    #[error("bus spec {spec:?} has no scheme; expected can:IFACE, log:PATH or log:-")]
    MissingScheme {
        /// The spec as given.
        spec: String,
    },
    /// A scheme other than `can` or `log`.
    #[error("unknown bus scheme {scheme:?}; expected can:IFACE, log:PATH or log:-")]
    UnknownScheme {
        /// The scheme as given.
        scheme: String,
    },
    /// `can:` with a bad interface name.
    #[error("bad interface in {spec:?}: {source}")]
    Interface {
        /// The spec as given.
        spec: String,
        /// What is wrong with the name.
        source: InterfaceError,
    },
    /// `log:` with nothing after it.
    #[error("log: needs a path, or - for stdin/stdout")]
    EmptyPath,
}

impl FromStr for BusSpec {
    type Err = BusSpecError;

    fn from_str(spec: &str) -> Result<Self, Self::Err> {
        let Some((scheme, rest)) = spec.split_once(':') else {
            return Err(BusSpecError::MissingScheme {
                spec: spec.to_owned(),
            });
        };
        match scheme {
            "can" => {
                validate_interface(rest).map_err(|source| BusSpecError::Interface {
                    spec: spec.to_owned(),
                    source,
                })?;
                Ok(Self::Can(rest.to_owned()))
            }
            "log" => match rest {
                "" => Err(BusSpecError::EmptyPath),
                "-" => Ok(Self::Log(LogPath::Stdio)),
                path => Ok(Self::Log(LogPath::File(PathBuf::from(path)))),
            },
            other => Err(BusSpecError::UnknownScheme {
                scheme: other.to_owned(),
            }),
        }
    }
}

impl fmt::Display for BusSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Can(iface) => write!(f, "can:{iface}"),
            Self::Log(LogPath::Stdio) => f.write_str("log:-"),
            Self::Log(LogPath::File(path)) => write!(f, "log:{}", path.display()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_specs() {
        assert_eq!("can:vcan0".parse(), Ok(BusSpec::Can("vcan0".into())));
        assert_eq!("log:-".parse(), Ok(BusSpec::Log(LogPath::Stdio)));
        assert_eq!(
            "log:/tmp/a:b.log".parse(),
            Ok(BusSpec::Log(LogPath::File("/tmp/a:b.log".into())))
        );
        assert_eq!("log:".parse::<BusSpec>(), Err(BusSpecError::EmptyPath));
    }

    #[test]
    fn rejects_bad_specs() {
        assert!(matches!(
            "vcan0".parse::<BusSpec>(),
            Err(BusSpecError::MissingScheme { .. })
        ));
        assert!(matches!(
            "udp:1234".parse::<BusSpec>(),
            Err(BusSpecError::UnknownScheme { scheme }) if scheme == "udp"
        ));
        for (spec, want) in [
            ("can:", InterfaceError::Empty),
            ("can:abcdefghijklmnop", InterfaceError::TooLong { len: 16 }),
            ("can:a/b", InterfaceError::BadCharacter),
            ("can:a b", InterfaceError::BadCharacter),
            ("can:a:b", InterfaceError::BadCharacter),
            ("can:..", InterfaceError::BadCharacter),
        ] {
            match spec.parse::<BusSpec>() {
                Err(BusSpecError::Interface { source, .. }) => assert_eq!(source, want, "{spec}"),
                other => panic!("{spec}: {other:?}"),
            }
        }
    }

    #[test]
    fn display_round_trips() {
        for spec in ["can:vcan0", "log:-", "log:out/replay.log"] {
            let parsed: BusSpec = spec.parse().unwrap();
            assert_eq!(parsed.to_string(), spec);
        }
    }
}
