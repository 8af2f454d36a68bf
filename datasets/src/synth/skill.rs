//! How EPIC annotators narrate the skills the generator films: the annotation row's words and
//! EPIC-100 class ids.

use rand::Rng;

use crate::epic::ClassEntry;
use crate::taxonomy::Skill;
use zm_world::scene::PartKind;
pub use zm_world::skill::{SynthSkill, UnknownSynthSkill};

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

/// A narration as EPIC annotators would write it, with EPIC-100 class ids. Cupboard doors are
/// narrated either as the cupboard or as the door, which EPIC folds into the cupboard class.
pub fn narrate<R: Rng + ?Sized>(skill: SynthSkill, rng: &mut R) -> NarrationWords {
    let (verb, verb_class) = if skill.opens() {
        ("open", VERB_OPEN)
    } else {
        ("close", VERB_CLOSE)
    };
    let (noun, phrase) = match skill.part_kind() {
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
    let noun_class = match skill.part_kind() {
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
    fn names_match_the_taxonomy() {
        for skill in SynthSkill::ALL {
            assert_eq!(Skill::from(skill).name(), skill.name());
        }
    }

    #[test]
    fn narrations_classify_as_their_skill() {
        let taxonomy = Taxonomy::default_mapping();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        for skill in SynthSkill::ALL {
            for _ in 0..10 {
                let words = narrate(skill, &mut rng);
                assert_eq!(
                    taxonomy.classify(&[words.verb], &[words.noun]),
                    Some(skill.into()),
                    "{words:?}"
                );
            }
        }
    }
}
