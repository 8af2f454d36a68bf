//! The cells of the ablation table: which data each policy trains on, which policies train,
//! and how each row is evaluated (the paper's Tables 2–3 and Appendix D).

use serde::Serialize;
use zm_core::action::ActionRepr;
use zm_train::Arch;

use zm_robot::grasp::SelectionMode;
use zm_robot::tracking::Tracking;

/// One curation of a skill's synthetic video.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct DataVariant {
    pub name: &'static str,
    /// Future poses re-expressed in the current camera through SfM (`false`: strengthened H2R).
    pub sfm: bool,
    pub repr: ActionRepr,
}

/// Ours: SfM, relative translation and rotation composed in SE(3).
pub const OURS: DataVariant = DataVariant {
    name: "ours",
    sfm: true,
    repr: ActionRepr::RelTRelO,
};

/// Every curation the table needs.
pub const DATA_VARIANTS: [DataVariant; 6] = [
    OURS,
    DataVariant {
        name: "no_sfm",
        sfm: false,
        repr: ActionRepr::RelTRelO,
    },
    DataVariant {
        name: "abs_t_abs_o",
        sfm: true,
        repr: ActionRepr::AbsTAbsO,
    },
    DataVariant {
        name: "abs_t_rel_o",
        sfm: true,
        repr: ActionRepr::AbsTRelO,
    },
    DataVariant {
        name: "rel_t_abs_o",
        sfm: true,
        repr: ActionRepr::RelTAbsO,
    },
    DataVariant {
        name: "euler_rel_o",
        sfm: true,
        repr: ActionRepr::ZeromimicEuler,
    },
];

/// A policy to train: an architecture on a data variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct TrainCell {
    pub data: DataVariant,
    pub arch: Arch,
}

impl TrainCell {
    /// The folder name of this policy.
    pub fn name(&self) -> String {
        format!("{}-{}", self.arch.name(), self.data.name)
    }
}

/// Ours with ACT, the policy most rows use.
pub const OURS_ACT: TrainCell = TrainCell {
    data: OURS,
    arch: Arch::Act,
};

/// Every policy the table trains, per skill.
pub fn train_cells() -> Vec<TrainCell> {
    let mut cells: Vec<TrainCell> = DATA_VARIANTS
        .iter()
        .map(|&data| TrainCell {
            data,
            arch: Arch::Act,
        })
        .collect();
    cells.push(TrainCell {
        data: OURS,
        arch: Arch::Diffusion,
    });
    cells
}

/// The table's groups, in the paper's order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    /// Post-grasp, after a scripted successful grasp (Table 2).
    PostGrasp,
    /// Action representation (Table 3).
    Representation,
    /// ACT vs Diffusion Policy (Appendix D).
    Architecture,
    /// Grasp selection (Table 3).
    Grasping,
    /// The whole system: per-skill success and failures by stage.
    WholeSystem,
}

impl Group {
    pub fn title(self) -> &'static str {
        match self {
            Group::PostGrasp => "Post-grasp, after a scripted successful grasp",
            Group::Representation => "Action representation (post-grasp)",
            Group::Architecture => "Architecture (post-grasp)",
            Group::Grasping => "Grasping (whole pipeline)",
            Group::WholeSystem => "Whole system",
        }
    }
}

/// What drives the post-grasp phase of a row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RowPolicy {
    /// A trained policy.
    Trained(TrainCell),
    /// The VRB-like 2-D baseline on a trained policy's endpoint.
    VrbLike(TrainCell),
    /// Holding still (reference row).
    Zero,
    /// The sim's oracle (reference row).
    Scripted,
}

/// One row of the table (per skill).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EvalCell {
    pub group: Group,
    pub name: &'static str,
    pub policy: RowPolicy,
    pub scripted_grasp: bool,
    pub selection: SelectionMode,
    /// Steps executed per query (`None`: the whole chunk, as the paper does).
    pub steps_per_query: Option<usize>,
    /// How chunks are followed where a held part holds the arm back.
    pub tracking: Tracking,
}

impl EvalCell {
    /// The trained policy this row needs, if any.
    pub fn train_cell(&self) -> Option<TrainCell> {
        match self.policy {
            RowPolicy::Trained(c) | RowPolicy::VrbLike(c) => Some(c),
            RowPolicy::Zero | RowPolicy::Scripted => None,
        }
    }

    /// A short stable id: group and name.
    pub fn id(&self) -> String {
        format!("{:?}/{}", self.group, self.name).to_lowercase()
    }
}

/// Steps per query of the closed-loop variant: a chunk spans 1 s of human motion, which on a
/// door is most of its swing, so the paper's open-loop chunk is compared with re-planning.
pub const REQUERY_STEPS: usize = 3;

fn post_grasp(group: Group, name: &'static str, policy: RowPolicy) -> EvalCell {
    EvalCell {
        group,
        name,
        policy,
        scripted_grasp: true,
        selection: SelectionMode::paper(),
        steps_per_query: None,
        tracking: Tracking::Compliant,
    }
}

fn act(data: DataVariant) -> RowPolicy {
    RowPolicy::Trained(TrainCell {
        data,
        arch: Arch::Act,
    })
}

/// Every row, per skill.
pub fn eval_cells() -> Vec<EvalCell> {
    let [_, no_sfm, abs_abs, abs_rel, rel_abs, euler] = DATA_VARIANTS;
    let pipeline = |name, selection| EvalCell {
        group: Group::Grasping,
        name,
        policy: RowPolicy::Trained(OURS_ACT),
        scripted_grasp: false,
        selection,
        steps_per_query: None,
        tracking: Tracking::Compliant,
    };
    vec![
        post_grasp(Group::PostGrasp, "ours (SfM, relT+relO)", act(OURS)),
        post_grasp(Group::PostGrasp, "w/o SfM (H2R+)", act(no_sfm)),
        post_grasp(
            Group::PostGrasp,
            "VRB-like 2-D",
            RowPolicy::VrbLike(OURS_ACT),
        ),
        EvalCell {
            steps_per_query: Some(REQUERY_STEPS),
            ..post_grasp(
                Group::PostGrasp,
                "ours, re-querying every 3 steps",
                act(OURS),
            )
        },
        EvalCell {
            tracking: Tracking::Absolute,
            ..post_grasp(
                Group::PostGrasp,
                "ours, absolute tracking (no give-way)",
                act(OURS),
            )
        },
        post_grasp(Group::PostGrasp, "zero motion (reference)", RowPolicy::Zero),
        post_grasp(
            Group::PostGrasp,
            "scripted oracle (reference)",
            RowPolicy::Scripted,
        ),
        post_grasp(Group::Representation, "relT+relO (ours)", act(OURS)),
        post_grasp(Group::Representation, "absT+absO", act(abs_abs)),
        post_grasp(Group::Representation, "absT+relO", act(abs_rel)),
        post_grasp(Group::Representation, "relT+absO", act(rel_abs)),
        post_grasp(
            Group::Representation,
            "relT+relO Euler-add (official)",
            act(euler),
        ),
        post_grasp(Group::Architecture, "ACT (ours)", act(OURS)),
        post_grasp(
            Group::Architecture,
            "Diffusion Policy",
            RowPolicy::Trained(TrainCell {
                data: OURS,
                arch: Arch::Diffusion,
            }),
        ),
        pipeline("affordance + grasp sampler (ours)", SelectionMode::paper()),
        pipeline("score only", SelectionMode::ScoreOnly),
        pipeline("affordance point only", SelectionMode::AffordancePointOnly),
        EvalCell {
            group: Group::WholeSystem,
            name: "ZeroMimic pipeline",
            policy: RowPolicy::Trained(OURS_ACT),
            scripted_grasp: false,
            selection: SelectionMode::paper(),
            steps_per_query: None,
            tracking: Tracking::Compliant,
        },
        EvalCell {
            group: Group::WholeSystem,
            name: "ZeroMimic pipeline, absolute tracking (no give-way)",
            policy: RowPolicy::Trained(OURS_ACT),
            scripted_grasp: false,
            selection: SelectionMode::paper(),
            steps_per_query: None,
            tracking: Tracking::Absolute,
        },
        EvalCell {
            group: Group::WholeSystem,
            name: "ZeroMimic pipeline, re-querying every 3 steps",
            policy: RowPolicy::Trained(OURS_ACT),
            scripted_grasp: false,
            selection: SelectionMode::paper(),
            steps_per_query: Some(REQUERY_STEPS),
            tracking: Tracking::Compliant,
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_row_policy_is_trained_and_names_are_unique() {
        let trained = train_cells();
        let mut ids = std::collections::BTreeSet::new();
        for cell in eval_cells() {
            if let Some(t) = cell.train_cell() {
                assert!(trained.contains(&t), "{}", cell.id());
            }
            assert!(ids.insert(cell.id()), "{}", cell.id());
        }
        let names: std::collections::BTreeSet<String> =
            trained.iter().map(TrainCell::name).collect();
        assert_eq!(names.len(), trained.len());
    }
}
