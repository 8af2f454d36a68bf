//! The skills the world can stage: the generator films a person doing one, the simulator asks a
//! robot to do it. Each names the part it moves and which way.

use core::fmt;
use core::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::scene::PartKind;

/// A skill the world can stage. Its name is the taxonomy's snake_case skill name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SynthSkill {
    SlideOpening,
    SlideClosing,
    HingeOpening,
    HingeClosing,
}

impl SynthSkill {
    pub const ALL: [SynthSkill; 4] = [
        SynthSkill::SlideOpening,
        SynthSkill::SlideClosing,
        SynthSkill::HingeOpening,
        SynthSkill::HingeClosing,
    ];

    pub fn name(self) -> &'static str {
        match self {
            SynthSkill::SlideOpening => "slide_opening",
            SynthSkill::SlideClosing => "slide_closing",
            SynthSkill::HingeOpening => "hinge_opening",
            SynthSkill::HingeClosing => "hinge_closing",
        }
    }

    /// The kind of part the skill moves.
    pub fn part_kind(self) -> PartKind {
        match self {
            SynthSkill::SlideOpening | SynthSkill::SlideClosing => PartKind::Drawer,
            SynthSkill::HingeOpening | SynthSkill::HingeClosing => PartKind::Door,
        }
    }

    /// Whether the part ends more open than it starts.
    pub fn opens(self) -> bool {
        matches!(self, SynthSkill::SlideOpening | SynthSkill::HingeOpening)
    }
}

impl fmt::Display for SynthSkill {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, thiserror::Error)]
#[error(
    "the generator cannot film skill '{0}' (it films slide_opening, slide_closing, hinge_opening, hinge_closing)"
)]
pub struct UnknownSynthSkill(pub String);

impl FromStr for SynthSkill {
    type Err = UnknownSynthSkill;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let wanted = s.trim().replace(['-', ' '], "_");
        SynthSkill::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(&wanted))
            .ok_or_else(|| UnknownSynthSkill(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back() {
        for skill in SynthSkill::ALL {
            assert_eq!(skill.name().parse::<SynthSkill>().ok(), Some(skill));
            assert_eq!(skill.to_string(), skill.name());
        }
        assert_eq!(
            "Slide-Opening".parse::<SynthSkill>().ok(),
            Some(SynthSkill::SlideOpening)
        );
        assert!("pouring".parse::<SynthSkill>().is_err());
    }
}
