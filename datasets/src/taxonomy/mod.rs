//! The skill taxonomy: the paper's nine post-grasp skills and which narrations train each one.
//!
//! The mapping is data (a TOML file, see `default.toml` beside this file) so a user can retarget
//! skills to other verbs and nouns without rebuilding.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::ReadError;

/// The shipped mapping from skills to EPIC verbs and nouns.
pub const DEFAULT_TAXONOMY: &str = include_str!("default.toml");

/// The paper's nine skills.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Skill {
    HingeOpening,
    HingeClosing,
    SlideOpening,
    SlideClosing,
    Pouring,
    Picking,
    Placing,
    Cutting,
    Stirring,
}

impl Skill {
    pub const ALL: [Skill; 9] = [
        Skill::HingeOpening,
        Skill::HingeClosing,
        Skill::SlideOpening,
        Skill::SlideClosing,
        Skill::Pouring,
        Skill::Picking,
        Skill::Placing,
        Skill::Cutting,
        Skill::Stirring,
    ];

    pub fn name(&self) -> &'static str {
        match self {
            Skill::HingeOpening => "hinge_opening",
            Skill::HingeClosing => "hinge_closing",
            Skill::SlideOpening => "slide_opening",
            Skill::SlideClosing => "slide_closing",
            Skill::Pouring => "pouring",
            Skill::Picking => "picking",
            Skill::Placing => "placing",
            Skill::Cutting => "cutting",
            Skill::Stirring => "stirring",
        }
    }
}

impl fmt::Display for Skill {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, thiserror::Error)]
#[error(
    "unknown skill '{0}' (expected one of: hinge_opening, hinge_closing, slide_opening, slide_closing, pouring, picking, placing, cutting, stirring)"
)]
pub struct UnknownSkill(pub String);

impl FromStr for Skill {
    type Err = UnknownSkill;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let wanted = s.trim().replace(['-', ' '], "_");
        Skill::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(&wanted))
            .ok_or_else(|| UnknownSkill(s.to_string()))
    }
}

/// The verbs and nouns of one skill.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkillRule {
    pub verbs: Vec<String>,
    #[serde(default)]
    pub nouns: Vec<String>,
}

impl SkillRule {
    /// Whether a narration with these verb and noun keys belongs to the skill. Each argument is a
    /// list of alternatives (the class key and the narration's own word).
    pub fn matches(&self, verbs: &[&str], nouns: &[&str]) -> bool {
        let any_in = |wanted: &[String], given: &[&str]| {
            given
                .iter()
                .any(|g| wanted.iter().any(|w| w.eq_ignore_ascii_case(g.trim())))
        };
        any_in(&self.verbs, verbs) && (self.nouns.is_empty() || any_in(&self.nouns, nouns))
    }
}

/// A skill → rule mapping, as read from TOML.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Taxonomy {
    pub skills: BTreeMap<Skill, SkillRule>,
}

impl Taxonomy {
    /// The shipped default mapping.
    pub fn default_mapping() -> Self {
        // The default is compiled in and tested; failing to parse it is a build defect.
        Self::from_toml(DEFAULT_TAXONOMY, Path::new("taxonomy/default.toml"))
            .unwrap_or_else(|e| unreachable!("the shipped taxonomy parses: {e}"))
    }

    /// Parses a mapping; every skill it lists needs at least one verb (a rule with none would
    /// match no narration, silently).
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, ReadError> {
        let taxonomy: Self = toml::from_str(text).map_err(|e| {
            let field = e
                .span()
                .map(|s| format!("bytes {}..{}", s.start, s.end))
                .unwrap_or_default();
            ReadError::field(path, field, e.message())
        })?;
        for (skill, rule) in &taxonomy.skills {
            if !rule.verbs.iter().any(|v| !v.trim().is_empty()) {
                return Err(ReadError::field(
                    path,
                    format!("skills.{skill}.verbs"),
                    "empty: a skill needs at least one verb",
                ));
            }
        }
        Ok(taxonomy)
    }

    pub fn read(path: &Path) -> Result<Self, ReadError> {
        let text = std::fs::read_to_string(path).map_err(|e| ReadError::io(path, e))?;
        Self::from_toml(&text, path)
    }

    /// The skill a narration belongs to, if any. `main_nouns` are the narration's own noun (EPIC's
    /// `noun` column and its class key); `other_nouns` the rest of `all_nouns`. The main noun is
    /// tried first, over every skill in order, and only then the others: the object acted on
    /// decides, so "open drawer" that also names a cupboard stays a drawer.
    pub fn classify(
        &self,
        verbs: &[&str],
        main_nouns: &[&str],
        other_nouns: &[&str],
    ) -> Option<Skill> {
        [main_nouns, other_nouns].into_iter().find_map(|nouns| {
            self.skills
                .iter()
                .find(|(_, rule)| rule.matches(verbs, nouns))
                .map(|(s, _)| *s)
        })
    }

    pub fn rule(&self, skill: Skill) -> Option<&SkillRule> {
        self.skills.get(&skill)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_covers_all_nine_skills() {
        let t = Taxonomy::default_mapping();
        for s in Skill::ALL {
            assert!(t.rule(s).is_some(), "{s} missing from the default taxonomy");
        }
    }

    #[test]
    fn slide_is_drawer_and_hinge_is_cupboard() {
        let t = Taxonomy::default_mapping();
        assert_eq!(
            t.classify(&["open"], &["drawer"], &[]),
            Some(Skill::SlideOpening)
        );
        assert_eq!(
            t.classify(&["close"], &["drawer"], &[]),
            Some(Skill::SlideClosing)
        );
        assert_eq!(
            t.classify(&["open"], &["cupboard"], &[]),
            Some(Skill::HingeOpening)
        );
        assert_eq!(
            t.classify(&["close"], &["fridge"], &[]),
            Some(Skill::HingeClosing)
        );
        assert_eq!(t.classify(&["pour"], &["water"], &[]), Some(Skill::Pouring));
        assert_eq!(t.classify(&["wash"], &["plate"], &[]), None);
    }

    #[test]
    fn skill_names_parse() {
        for s in Skill::ALL {
            assert_eq!(s.name().parse::<Skill>().unwrap(), s);
        }
        assert_eq!(
            "slide-opening".parse::<Skill>().unwrap(),
            Skill::SlideOpening
        );
        assert!("juggling".parse::<Skill>().is_err());
    }

    #[test]
    fn a_skill_without_verbs_is_refused_by_field() {
        let err = Taxonomy::from_toml("[skills.pouring]\nverbs = [\" \"]", Path::new("my.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("my.toml") && err.contains("verbs"), "{err}");
    }

    #[test]
    fn bad_toml_names_the_file() {
        let err =
            Taxonomy::from_toml("[skills.flying]\nverbs = []", Path::new("my.toml")).unwrap_err();
        assert!(err.to_string().starts_with("my.toml"), "{err}");
    }
}
