//! The four articulated-furniture skills the generator can film, and how EPIC would narrate them.

use std::fmt;
use std::str::FromStr;

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::epic::ClassEntry;
use crate::scene::PartKind;
use crate::taxonomy::Skill;

/// A skill the generator can film. Its name is the taxonomy's snake_case skill name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SynthSkill {
    SlideOpening,
    SlideClosing,
    HingeOpening,
    HingeClosing,
}

/// EPIC-100 class ids of the verbs and nouns the generator narrates with.
pub const VERB_OPEN: u32 = 3;
pub const VERB_CLOSE: u32 = 4;
pub const NOUN_CUPBOARD: u32 = 3;
pub const NOUN_DRAWER: u32 = 8;

/// What one clip's annotation row says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NarrationWords {
    pub narration: String,
    pub verb: &'static str,
    pub verb_class: u32,
    pub noun: &'static str,
    pub noun_class: u32,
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

    /// A narration as EPIC annotators would write it, with EPIC-100 class ids. Cupboard doors are
    /// narrated either as the cupboard or as the door, which EPIC folds into the cupboard class.
    pub fn narrate<R: Rng + ?Sized>(self, rng: &mut R) -> NarrationWords {
        let (verb, verb_class) = if self.opens() {
            ("open", VERB_OPEN)
        } else {
            ("close", VERB_CLOSE)
        };
        let (noun, phrase) = match self.part_kind() {
            PartKind::Drawer => ("drawer", *pick(rng, &["drawer", "drawer", "the drawer"])),
            PartKind::Door => {
                let noun = *pick(rng, &["cupboard", "cupboard", "door"]);
                (
                    noun,
                    if noun == "door" {
                        "cupboard door"
                    } else {
                        "cupboard"
                    },
                )
            }
        };
        let noun_class = match self.part_kind() {
            PartKind::Drawer => NOUN_DRAWER,
            PartKind::Door => NOUN_CUPBOARD,
        };
        NarrationWords {
            narration: format!("{verb} {phrase}"),
            verb,
            verb_class,
            noun,
            noun_class,
        }
    }
}

fn pick<'a, R: Rng + ?Sized, T>(rng: &mut R, items: &'a [T]) -> &'a T {
    &items[rng.random_range(0..items.len())]
}

impl From<SynthSkill> for Skill {
    fn from(skill: SynthSkill) -> Skill {
        match skill {
            SynthSkill::SlideOpening => Skill::SlideOpening,
            SynthSkill::SlideClosing => Skill::SlideClosing,
            SynthSkill::HingeOpening => Skill::HingeOpening,
            SynthSkill::HingeClosing => Skill::HingeClosing,
        }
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

/// The verb class table rows the generated annotations refer to (EPIC-100 ids and keys).
pub fn verb_classes() -> Vec<ClassEntry> {
    vec![
        class(VERB_OPEN, "open", &["open"], "access"),
        class(VERB_CLOSE, "close", &["close"], "block"),
    ]
}

/// The noun class table rows the generated annotations refer to (EPIC-100 ids and keys).
pub fn noun_classes() -> Vec<ClassEntry> {
    vec![
        class(
            NOUN_CUPBOARD,
            "cupboard",
            &["cupboard", "door"],
            "furniture",
        ),
        class(NOUN_DRAWER, "drawer", &["drawer"], "furniture"),
    ]
}

fn class(id: u32, key: &str, instances: &[&str], category: &str) -> ClassEntry {
    ClassEntry {
        id,
        key: key.to_owned(),
        instances: instances.iter().map(|s| (*s).to_owned()).collect(),
        category: category.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::taxonomy::Taxonomy;
    use rand::SeedableRng;

    #[test]
    fn names_parse_back_and_match_the_taxonomy() {
        for skill in SynthSkill::ALL {
            assert_eq!(skill.name().parse::<SynthSkill>().ok(), Some(skill));
            assert_eq!(Skill::from(skill).name(), skill.name());
        }
        assert!("pouring".parse::<SynthSkill>().is_err());
    }

    #[test]
    fn narrations_classify_as_their_skill() {
        let taxonomy = Taxonomy::default_mapping();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        for skill in SynthSkill::ALL {
            for _ in 0..10 {
                let words = skill.narrate(&mut rng);
                assert_eq!(
                    taxonomy.classify(&[words.verb], &[words.noun]),
                    Some(skill.into()),
                    "{words:?}"
                );
            }
        }
    }
}
