//! How EPIC annotators narrate the skills the generator films: the annotation row's words and
//! EPIC-100 class ids.

use rand::Rng;

use crate::epic::ClassEntry;
use crate::taxonomy::Skill;
use zm_world::object::{ObjectKind, ObjectStage};
use zm_world::scene::PartKind;
use zm_world::skill::{ObjectSkill, SkillTarget};
pub use zm_world::skill::{SynthSkill, UnknownSynthSkill};

/// EPIC-100 class ids of the verbs and nouns the generator narrates with
/// (`EPIC_100_verb_classes.csv`, `EPIC_100_noun_classes_v2.csv`).
pub const VERB_TAKE: u32 = 0;
pub const VERB_PUT: u32 = 1;
pub const VERB_OPEN: u32 = 3;
pub const VERB_CLOSE: u32 = 4;
pub const VERB_CUT: u32 = 7;
pub const VERB_POUR: u32 = 9;
pub const VERB_MIX: u32 = 10;
pub const NOUN_SPOON: u32 = 1;
pub const NOUN_CUPBOARD: u32 = 3;
pub const NOUN_KNIFE: u32 = 4;
pub const NOUN_PAN: u32 = 5;
pub const NOUN_BOWL: u32 = 7;
pub const NOUN_DRAWER: u32 = 8;
pub const NOUN_CUP: u32 = 13;
pub const NOUN_BAG: u32 = 19;
pub const NOUN_SPATULA: u32 = 20;
pub const NOUN_WATER: u32 = 27;
pub const NOUN_POT: u32 = 29;
pub const NOUN_CAN: u32 = 61;
pub const NOUN_TOFU: u32 = 81;
pub const NOUN_LADLE: u32 = 97;
pub const NOUN_BANANA: u32 = 146;
pub const NOUN_CAKE: u32 = 175;
/// EPIC has no marker class: annotators file a marker under pen.
pub const NOUN_PEN: u32 = 291;

/// What one clip's annotation row says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NarrationWords {
    pub narration: String,
    pub verb: &'static str,
    pub verb_class: u32,
    pub noun: &'static str,
    pub noun_class: u32,
}

/// A narration as EPIC annotators would write it, with EPIC-100 class ids. An object skill is
/// narrated by what `stage` holds (it must be given for one).
pub fn narrate<R: Rng + ?Sized>(
    skill: SynthSkill,
    stage: Option<&ObjectStage>,
    rng: &mut R,
) -> NarrationWords {
    match (skill.target(), stage) {
        (SkillTarget::Part(kind), _) => narrate_part(skill, kind, rng),
        (SkillTarget::Object(object_skill), Some(stage)) => {
            narrate_object(object_skill, stage, rng)
        }
        (SkillTarget::Object(object_skill), None) => NarrationWords {
            narration: object_skill_verb(object_skill).0.to_owned(),
            verb: object_skill_verb(object_skill).0,
            verb_class: object_skill_verb(object_skill).1,
            noun: "water",
            noun_class: NOUN_WATER,
        },
    }
}

/// The verb word and class of an object skill.
fn object_skill_verb(skill: ObjectSkill) -> (&'static str, u32) {
    match skill {
        ObjectSkill::Pouring => ("pour", VERB_POUR),
        ObjectSkill::Picking => ("pick-up", VERB_TAKE),
        ObjectSkill::Placing => ("put", VERB_PUT),
        ObjectSkill::Cutting => ("cut", VERB_CUT),
        ObjectSkill::Stirring => ("stir", VERB_MIX),
    }
}

/// The noun word and class a narration names an object by.
fn object_noun(kind: ObjectKind) -> (&'static str, u32) {
    match kind {
        ObjectKind::Bowl => ("bowl", NOUN_BOWL),
        ObjectKind::Cup => ("cup", NOUN_CUP),
        ObjectKind::Can => ("can", NOUN_CAN),
        ObjectKind::Banana => ("banana", NOUN_BANANA),
        ObjectKind::Marker => ("pen", NOUN_PEN),
        ObjectKind::Spoon => ("spoon", NOUN_SPOON),
        ObjectKind::Bag => ("bag", NOUN_BAG),
        ObjectKind::Knife => ("knife", NOUN_KNIFE),
        ObjectKind::Ladle => ("ladle", NOUN_LADLE),
        ObjectKind::Spatula => ("spatula", NOUN_SPATULA),
        ObjectKind::Pot => ("pot", NOUN_POT),
        ObjectKind::Pan => ("pan", NOUN_PAN),
        ObjectKind::Tofu => ("tofu", NOUN_TOFU),
        ObjectKind::Cake => ("cake", NOUN_CAKE),
    }
}

/// "pour water into pot", "pick up can", "put bowl down", "cut tofu", "stir pan", ...: the noun
/// is what is poured, the object taken or put, the food cut, the container stirred.
fn narrate_object<R: Rng + ?Sized>(
    skill: ObjectSkill,
    stage: &ObjectStage,
    rng: &mut R,
) -> NarrationWords {
    let held = object_noun(stage.held.object.kind);
    let companion = stage.companion.as_ref().map(|c| object_noun(c.object.kind));
    let (verb, verb_class) = object_skill_verb(skill);
    let (narration, verb, (noun, noun_class)) = match skill {
        ObjectSkill::Pouring => {
            let into = companion.map_or(String::new(), |(n, _)| format!(" into {n}"));
            (format!("pour water{into}"), verb, ("water", NOUN_WATER))
        }
        ObjectSkill::Picking => {
            let (text, word) = *pick(
                rng,
                &[("pick up", "pick-up"), ("take", "take"), ("grab", "grab")],
            );
            (format!("{text} {}", held.0), word, held)
        }
        ObjectSkill::Placing => {
            let (text, word) = *pick(
                rng,
                &[("put down", "put-down"), ("place", "place"), ("put", "put")],
            );
            (format!("{text} {}", held.0), word, held)
        }
        ObjectSkill::Cutting => {
            let word = *pick(rng, &["cut", "slice", "chop"]);
            let food = companion.unwrap_or(held);
            (format!("{word} {}", food.0), word, food)
        }
        ObjectSkill::Stirring => {
            let word = *pick(rng, &["stir", "mix"]);
            let container = companion.unwrap_or(held);
            (format!("{word} {}", container.0), word, container)
        }
    };
    NarrationWords {
        narration,
        verb,
        verb_class,
        noun,
        noun_class,
    }
}

/// Cupboard doors are narrated either as the cupboard or as the door, which EPIC folds into the
/// cupboard class.
fn narrate_part<R: Rng + ?Sized>(skill: SynthSkill, kind: PartKind, rng: &mut R) -> NarrationWords {
    let (verb, verb_class) = if skill.opens() {
        ("open", VERB_OPEN)
    } else {
        ("close", VERB_CLOSE)
    };
    let (noun, phrase) = match kind {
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
    let noun_class = match kind {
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
            SynthSkill::Pouring => Skill::Pouring,
            SynthSkill::Picking => Skill::Picking,
            SynthSkill::Placing => Skill::Placing,
            SynthSkill::Cutting => Skill::Cutting,
            SynthSkill::Stirring => Skill::Stirring,
        }
    }
}

/// The verb class table rows the generated annotations refer to (EPIC-100 ids and keys).
pub fn verb_classes() -> Vec<ClassEntry> {
    vec![
        class(VERB_TAKE, "take", &["take", "pick-up", "grab"], "retrieve"),
        class(VERB_PUT, "put", &["put", "put-down", "place"], "leave"),
        class(VERB_OPEN, "open", &["open"], "access"),
        class(VERB_CLOSE, "close", &["close"], "block"),
        class(VERB_CUT, "cut", &["cut", "slice", "chop"], "split"),
        class(VERB_POUR, "pour", &["pour"], "merge"),
        class(VERB_MIX, "mix", &["mix", "stir"], "merge"),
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
        class(NOUN_SPOON, "spoon", &["spoon"], "cutlery"),
        class(NOUN_KNIFE, "knife", &["knife"], "cutlery"),
        class(NOUN_PAN, "pan", &["pan"], "cookware"),
        class(NOUN_BOWL, "bowl", &["bowl"], "crockery"),
        class(NOUN_CUP, "cup", &["cup"], "crockery"),
        class(NOUN_BAG, "bag", &["bag"], "containers"),
        class(NOUN_SPATULA, "spatula", &["spatula"], "utensils"),
        class(NOUN_WATER, "water", &["water"], "drinks"),
        class(NOUN_POT, "pot", &["pot"], "cookware"),
        class(NOUN_CAN, "can", &["can"], "containers"),
        class(NOUN_TOFU, "tofu", &["tofu"], "meat and substitute"),
        class(NOUN_LADLE, "ladle", &["ladle"], "utensils"),
        class(NOUN_BANANA, "banana", &["banana"], "fruits and nuts"),
        class(NOUN_CAKE, "cake", &["cake"], "baked goods and grains"),
        class(NOUN_PEN, "pen", &["pen"], "utensils"),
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
    use zm_world::object::StageArea;

    fn skill_stage<R: Rng>(skill: SynthSkill, rng: &mut R) -> Option<ObjectStage> {
        let area = StageArea {
            x: [0.0, 1.5],
            y: [-0.3, -0.1],
            z: 0.9,
        };
        match skill.target() {
            SkillTarget::Object(s) => Some(ObjectStage::random(rng, s, &area)),
            SkillTarget::Part(_) => None,
        }
    }

    #[test]
    fn narrations_use_the_epic_class_of_their_words() {
        let verbs = verb_classes();
        let nouns = noun_classes();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for skill in SynthSkill::ALL {
            for _ in 0..20 {
                let stage = skill_stage(skill, &mut rng);
                let w = narrate(skill, stage.as_ref(), &mut rng);
                let verb = verbs.iter().find(|c| c.id == w.verb_class).unwrap();
                assert!(verb.instances.iter().any(|i| i == w.verb), "{w:?}");
                let noun = nouns.iter().find(|c| c.id == w.noun_class).unwrap();
                assert!(noun.instances.iter().any(|i| i == w.noun), "{w:?}");
                assert!(w.narration.contains(w.noun), "{w:?}");
            }
        }
    }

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
                let stage = skill_stage(skill, &mut rng);
                let words = narrate(skill, stage.as_ref(), &mut rng);
                // As curation reads a row: its words and its classes' keys.
                let verb_key = verb_classes()
                    .into_iter()
                    .find(|c| c.id == words.verb_class);
                let noun_key = noun_classes()
                    .into_iter()
                    .find(|c| c.id == words.noun_class);
                let verbs = [words.verb, verb_key.as_ref().map_or("", |c| c.key.as_str())];
                let nouns = [words.noun, noun_key.as_ref().map_or("", |c| c.key.as_str())];
                assert_eq!(
                    taxonomy.classify(&verbs, &nouns, &[]),
                    Some(skill.into()),
                    "{words:?}"
                );
            }
        }
    }
}
