use serde::{Deserialize, Serialize};

use cmflow_geometry::BoxCentre;

/// Whether to reproduce the official CMFlow code's quirks (SPEC §9) or use the corrected
/// behaviour (SPEC §11). Default: fixed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Compat {
    /// The correct behaviour (cmflow's default).
    #[default]
    Fixed,
    /// Reproduce the official code, to compare with the published tables.
    Official,
}

impl Compat {
    /// How a label's location maps to the box centre (§9 item 2).
    pub fn box_centre(&self) -> BoxCentre {
        match self {
            Compat::Fixed => BoxCentre::BottomCentre,
            Compat::Official => BoxCentre::LocationIsCentre,
        }
    }
}

impl std::str::FromStr for Compat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "fixed" => Ok(Compat::Fixed),
            "official" => Ok(Compat::Official),
            other => Err(format!("unknown compat {other:?} (expected fixed or official)")),
        }
    }
}
