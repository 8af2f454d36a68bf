//! The taxonomy on real EPIC-KITCHENS-100 rows: each of the nine skills, and the narrations that
//! must stay out. The rows in `tests/data/epic_rows/annotations/` are copied verbatim from the
//! public `epic-kitchens-100-annotations` repository (`EPIC_100_validation.csv`, and the class
//! tables' rows for the ids they use).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use zm_datasets::curate::{classify_row, select_clips};
use zm_datasets::epic::{ClassEntry, read_annotations, read_classes};
use zm_datasets::taxonomy::{Skill, Taxonomy};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/epic_rows")
}

fn classes(name: &str) -> BTreeMap<u32, ClassEntry> {
    read_classes(root().join("annotations").join(name))
        .unwrap()
        .into_iter()
        .map(|c| (c.id, c))
        .collect()
}

/// Each row's narration id and the skill it must train (`None`: no skill).
const EXPECTED: [(&str, Option<Skill>); 16] = [
    ("P01_12_1", Some(Skill::SlideOpening)),   // open drawer
    ("P01_12_10", Some(Skill::SlideClosing)),  // close drawer
    ("P01_12_12", Some(Skill::HingeOpening)),  // open cupboard
    ("P04_10_32", Some(Skill::HingeOpening)),  // open cupboard of the fridge
    ("P01_11_147", Some(Skill::HingeClosing)), // close fridge
    ("P10_03_62", Some(Skill::HingeClosing)),  // close the door of the refrigerator
    ("P01_12_52", Some(Skill::Pouring)),       // pour milk
    ("P02_12_112", Some(Skill::Picking)),      // pick up tray
    ("P01_12_13", Some(Skill::Placing)),       // put cutting board into cupboard
    ("P01_11_33", Some(Skill::Cutting)),       // cut pizza
    ("P01_14_120", Some(Skill::Stirring)),     // stir aubergine
    ("P02_12_18", Some(Skill::Stirring)),      // mix tahini
    ("P08_09_126", None),                      // open lid: a container's lid is not furniture
    ("P08_09_92", None),                       // close lid
    ("P10_03_81", None),                       // open the lid of the bottle
    ("P01_11_11", None),                       // open bin
];

#[test]
fn real_rows_train_their_skill() {
    let taxonomy = Taxonomy::default_mapping();
    let rows = read_annotations(root().join("annotations/EPIC_100_validation.csv")).unwrap();
    assert_eq!(rows.len(), EXPECTED.len());
    let (verbs, nouns) = (
        classes("EPIC_100_verb_classes.csv"),
        classes("EPIC_100_noun_classes.csv"),
    );
    let by_id: BTreeMap<_, _> = rows.iter().map(|n| (n.narration_id.as_str(), n)).collect();
    for (id, want) in EXPECTED {
        let row = by_id[id];
        assert_eq!(
            classify_row(&taxonomy, row, &verbs, &nouns),
            want,
            "{id} '{}'",
            row.narration
        );
    }
    // Every skill is covered by at least one real row.
    for skill in Skill::ALL {
        assert!(
            EXPECTED.iter().any(|(_, s)| *s == Some(skill)),
            "no real row for {skill}"
        );
    }
}

#[test]
fn curation_selects_the_same_rows() {
    let selected = select_clips(&root(), &Taxonomy::default_mapping()).unwrap();
    let mut got: Vec<(String, Skill)> = selected
        .into_iter()
        .flat_map(|(skill, rows)| rows.into_iter().map(move |n| (n.narration_id, skill)))
        .collect();
    got.sort();
    let mut want: Vec<(String, Skill)> = EXPECTED
        .iter()
        .filter_map(|(id, s)| s.map(|s| (id.to_string(), s)))
        .collect();
    want.sort();
    assert_eq!(got, want);
}

#[test]
fn the_main_noun_decides_before_the_others() {
    let taxonomy = Taxonomy::default_mapping();
    let rows = read_annotations(root().join("annotations/EPIC_100_validation.csv")).unwrap();
    let (verbs, nouns) = (
        classes("EPIC_100_verb_classes.csv"),
        classes("EPIC_100_noun_classes.csv"),
    );
    // "open drawer" (P01_12_1) narrated with a cupboard beside it: still the drawer. Taken in
    // skill order over all nouns at once, hinge opening came first and won.
    let mut row = rows
        .iter()
        .find(|n| n.narration_id == "P01_12_1")
        .unwrap()
        .clone();
    row.narration = "open drawer under cupboard".into();
    row.all_nouns.push("cupboard".into());
    row.all_noun_classes.push(3);
    assert_eq!(
        classify_row(&taxonomy, &row, &verbs, &nouns),
        Some(Skill::SlideOpening)
    );
    // A main noun that matches no skill lets a secondary one decide.
    row.noun = "handle".into();
    row.noun_class = 9999;
    row.all_nouns = vec!["handle".into(), "cupboard".into()];
    row.all_noun_classes = vec![9999, 3];
    assert_eq!(
        classify_row(&taxonomy, &row, &verbs, &nouns),
        Some(Skill::HingeOpening)
    );
}
