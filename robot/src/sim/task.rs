//! What a simulated episode asks for: which skill, which part, where its joint starts and where
//! the goal is, and when it counts as done.

use rand::Rng;
use zm_world::scene::{Joint, PartKind};
use zm_world::skill::SynthSkill;

#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    #[error(
        "cannot tell the skill from task '{0}' (say e.g. 'open drawer', 'close cupboard', 'pour water into the pot', 'pick up the can', 'put the cup down', 'cut the tofu', 'stir the pan', or a skill name: slide_opening, slide_closing, hinge_opening, hinge_closing, pouring, picking, placing, cutting, stirring)"
    )]
    Unknown(String),
}

/// The verbs of the object skills, as EPIC's narrations say them.
const OBJECT_VERBS: [(SynthSkill, &[&str]); 5] = [
    (SynthSkill::Pouring, &["pour"]),
    (SynthSkill::Picking, &["pick", "take", "grab", "lift"]),
    (SynthSkill::Placing, &["place", "put", "set down"]),
    (SynthSkill::Cutting, &["cut", "slice", "chop"]),
    (SynthSkill::Stirring, &["stir", "mix"]),
];

/// The skill a task text asks for: a skill name; an open/close verb with a drawer or
/// cupboard/door noun; or exactly one object skill's verb ("pour water into the pot").
pub fn skill_from_task(task: &str) -> Result<SynthSkill, TaskError> {
    let text = task.trim().to_lowercase();
    if let Ok(skill) = text.parse::<SynthSkill>() {
        return Ok(skill);
    }
    let words: Vec<&str> = text
        .split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .collect();
    let has = |wanted: &[&str]| {
        wanted.iter().any(|w| {
            let phrase: Vec<&str> = w.split(' ').collect();
            words.windows(phrase.len()).any(|window| {
                window
                    .iter()
                    .zip(&phrase)
                    .all(|(word, p)| word.starts_with(p))
            })
        })
    };
    let opens = has(&["open", "pull"]);
    let closes = has(&["close", "shut", "push"]);
    let drawer = has(&["drawer"]);
    let hinge = has(&["cupboard", "door", "cabinet"]);
    let object: Vec<SynthSkill> = OBJECT_VERBS
        .iter()
        .filter(|(_, verbs)| has(verbs))
        .map(|(skill, _)| *skill)
        .collect();
    match (opens, closes, drawer, hinge, object.as_slice()) {
        (true, false, true, false, []) => Ok(SynthSkill::SlideOpening),
        (false, true, true, false, []) => Ok(SynthSkill::SlideClosing),
        (true, false, false, true, []) => Ok(SynthSkill::HingeOpening),
        (false, true, false, true, []) => Ok(SynthSkill::HingeClosing),
        (false, false, _, _, [skill]) => Ok(*skill),
        _ => Err(TaskError::Unknown(task.to_string())),
    }
}

/// One episode's task on one part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimTask {
    pub skill: SynthSkill,
    pub part: usize,
    pub q_start: f64,
    /// The joint position the goal image shows.
    pub q_goal: f64,
    /// Success once this fraction of the way from start to goal is covered.
    pub success_fraction: f64,
}

impl SimTask {
    /// Start and goal as the synthetic videos draw them: nearly closed ↔ well open.
    pub fn random<R: Rng + ?Sized>(
        rng: &mut R,
        skill: SynthSkill,
        part: usize,
        kind: PartKind,
        joint: &Joint,
        success_fraction: f64,
    ) -> SimTask {
        let closed = joint.at_fraction(rng.random_range(0.0..0.03));
        let open = match kind {
            PartKind::Drawer => joint.at_fraction(rng.random_range(0.7..0.9)),
            PartKind::Door => joint.clamp(rng.random_range(1.1..1.4)),
        };
        let (q_start, q_goal) = if skill.opens() {
            (closed, open)
        } else {
            (open, closed)
        };
        SimTask {
            skill,
            part,
            q_start,
            q_goal,
            success_fraction,
        }
    }

    /// How far from start (0) to goal (1) the joint at `q` is.
    pub fn fraction(&self, q: f64) -> f64 {
        let span = self.q_goal - self.q_start;
        if span.abs() < 1e-12 {
            1.0
        } else {
            (q - self.q_start) / span
        }
    }

    /// The joint position at which the task succeeds.
    pub fn q_success(&self) -> f64 {
        self.q_start + self.success_fraction * (self.q_goal - self.q_start)
    }

    pub fn succeeded(&self, q: f64) -> bool {
        self.fraction(q) >= self.success_fraction
    }

    /// +1 when the skill opens, −1 when it closes.
    pub fn direction(&self) -> f64 {
        if self.q_goal >= self.q_start {
            1.0
        } else {
            -1.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tasks_parse_from_text_and_skill_names() {
        assert_eq!(
            skill_from_task("open drawer").unwrap(),
            SynthSkill::SlideOpening
        );
        assert_eq!(
            skill_from_task("Close the cupboard door").unwrap(),
            SynthSkill::HingeClosing
        );
        assert_eq!(
            skill_from_task("hinge_opening").unwrap(),
            SynthSkill::HingeOpening
        );
        assert!(skill_from_task("open and close drawer").is_err());
        for (text, skill) in [
            ("pour water into the pot", SynthSkill::Pouring),
            ("Pick up the can", SynthSkill::Picking),
            ("put the cup down", SynthSkill::Placing),
            ("place the bowl on the counter", SynthSkill::Placing),
            ("cut the tofu", SynthSkill::Cutting),
            ("slice cake", SynthSkill::Cutting),
            ("stir the pan", SynthSkill::Stirring),
            ("stirring", SynthSkill::Stirring),
        ] {
            assert_eq!(skill_from_task(text).unwrap(), skill, "{text}");
        }
        // Two skills' verbs, or none, cannot be told apart; the error lists all nine.
        let err = skill_from_task("pick up the knife and cut the tofu")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("stirring") && err.contains("hinge_closing"),
            "{err}"
        );
        assert!(skill_from_task("wash the dishes").is_err());
        assert!(skill_from_task("open the cupboard and take a cup").is_err());
    }
}
