//! A corner of the vehicle: one type for the daemon's config and the simulator's scenarios, so
//! a wheel is named, ordered and indexed the same way on both sides of the bus.

use std::fmt;

use serde::{Deserialize, Serialize};

/// A wheel position, written `FL`, `FR`, `RL` or `RR` in configs and scenarios.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Corner {
    /// Front left.
    FL,
    /// Front right.
    FR,
    /// Rear left.
    RL,
    /// Rear right.
    RR,
}

impl Corner {
    /// All four, in DBC order (the order of the status bits and of the fusion's wheel slots).
    pub const ALL: [Corner; 4] = [Corner::FL, Corner::FR, Corner::RL, Corner::RR];

    /// `"FL"`, `"FR"`, `"RL"` or `"RR"`.
    pub const fn as_str(self) -> &'static str {
        match self {
            Corner::FL => "FL",
            Corner::FR => "FR",
            Corner::RL => "RL",
            Corner::RR => "RR",
        }
    }

    /// The same as [`Corner::as_str`].
    pub const fn name(self) -> &'static str {
        self.as_str()
    }

    /// 0 for FL .. 3 for RR.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Whether the wheel is on the front axle (its signals are in the `...Front` messages).
    pub const fn is_front(self) -> bool {
        matches!(self, Corner::FL | Corner::FR)
    }

    /// Whether the wheel is on the left side (it runs slower in a left turn).
    pub const fn is_left(self) -> bool {
        matches!(self, Corner::FL | Corner::RL)
    }
}

impl fmt::Display for Corner {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_indices_and_toml_agree() {
        for (i, c) in Corner::ALL.iter().enumerate() {
            assert_eq!(c.index(), i);
            let parsed: std::collections::BTreeMap<String, Corner> =
                toml::from_str(&format!("c = \"{c}\"")).unwrap();
            assert_eq!(parsed["c"], *c);
        }
        assert!(
            toml::from_str::<std::collections::BTreeMap<String, Corner>>("c = \"XX\"").is_err()
        );
        assert!(Corner::FL.is_front() && !Corner::RR.is_front());
        assert!(Corner::RL.is_left() && !Corner::FR.is_left());
    }
}
