//! The skills the world can stage: the generator films a person doing one, the simulator asks a
//! robot to do it. An articulated skill names the part it moves and which way; an object skill
//! names what the hand does with a free object ([`crate::object`]).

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
    Pouring,
    Picking,
    Placing,
    Cutting,
    Stirring,
}

/// What the hand does with a free object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectSkill {
    Pouring,
    Picking,
    Placing,
    Cutting,
    Stirring,
}

/// What a skill acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SkillTarget {
    /// An articulated part of the kitchen.
    Part(PartKind),
    /// A free object.
    Object(ObjectSkill),
}

impl ObjectSkill {
    pub const ALL: [ObjectSkill; 5] = [
        ObjectSkill::Pouring,
        ObjectSkill::Picking,
        ObjectSkill::Placing,
        ObjectSkill::Cutting,
        ObjectSkill::Stirring,
    ];
}

impl SynthSkill {
    /// The paper's nine skills.
    pub const ALL: [SynthSkill; 9] = [
        SynthSkill::SlideOpening,
        SynthSkill::SlideClosing,
        SynthSkill::HingeOpening,
        SynthSkill::HingeClosing,
        SynthSkill::Pouring,
        SynthSkill::Picking,
        SynthSkill::Placing,
        SynthSkill::Cutting,
        SynthSkill::Stirring,
    ];

    /// The five that move a free object.
    pub const OBJECT: [SynthSkill; 5] = [
        SynthSkill::Pouring,
        SynthSkill::Picking,
        SynthSkill::Placing,
        SynthSkill::Cutting,
        SynthSkill::Stirring,
    ];

    /// The four that move a drawer or a cupboard door.
    pub const ARTICULATED: [SynthSkill; 4] = [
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
            SynthSkill::Pouring => "pouring",
            SynthSkill::Picking => "picking",
            SynthSkill::Placing => "placing",
            SynthSkill::Cutting => "cutting",
            SynthSkill::Stirring => "stirring",
        }
    }

    /// What the skill acts on.
    pub fn target(self) -> SkillTarget {
        match self {
            SynthSkill::SlideOpening | SynthSkill::SlideClosing => {
                SkillTarget::Part(PartKind::Drawer)
            }
            SynthSkill::HingeOpening | SynthSkill::HingeClosing => {
                SkillTarget::Part(PartKind::Door)
            }
            SynthSkill::Pouring => SkillTarget::Object(ObjectSkill::Pouring),
            SynthSkill::Picking => SkillTarget::Object(ObjectSkill::Picking),
            SynthSkill::Placing => SkillTarget::Object(ObjectSkill::Placing),
            SynthSkill::Cutting => SkillTarget::Object(ObjectSkill::Cutting),
            SynthSkill::Stirring => SkillTarget::Object(ObjectSkill::Stirring),
        }
    }

    /// The kind of part an articulated skill moves; `None` for an object skill.
    pub fn part_kind(self) -> Option<PartKind> {
        match self.target() {
            SkillTarget::Part(kind) => Some(kind),
            SkillTarget::Object(_) => None,
        }
    }

    /// Whether the skill ends by letting go of what it holds (placing).
    pub fn releases(self) -> bool {
        self == SynthSkill::Placing
    }

    /// Whether the part ends more open than it starts (articulated skills).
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
    "unknown skill '{0}' (the skills: slide_opening, slide_closing, hinge_opening, hinge_closing, pouring, picking, placing, cutting, stirring)"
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
        assert_eq!(
            "pouring".parse::<SynthSkill>().ok(),
            Some(SynthSkill::Pouring)
        );
        let err = "pour".parse::<SynthSkill>().unwrap_err().to_string();
        for skill in SynthSkill::ALL {
            assert!(err.contains(skill.name()), "{err}");
        }
        assert!(
            SynthSkill::ARTICULATED
                .iter()
                .all(|s| s.part_kind().is_some())
        );
        assert_eq!(SynthSkill::Stirring.part_kind(), None);
    }
}
