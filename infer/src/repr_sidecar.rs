//! The action representation of a LeRobot checkpoint: LeRobot's `config.json` does not record
//! how the actions it was trained on encode a pose (the project's own `config.json` does), so a
//! caller names it, or the checkpoint directory carries [`SIDECAR_FILE`]:
//!
//! ```json
//! {"action_representation": "relT+relO"}
//! ```
//!
//! with the field name and spelling of the project's `config.json`.

use std::path::Path;

use serde::{Deserialize, Serialize};
use zm_core::action::ActionRepr;

use crate::error::InferError;

/// The sidecar's file name, next to LeRobot's `config.json`.
pub const SIDECAR_FILE: &str = "zeromimic_repr.json";

/// The sidecar's contents.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReprSidecar {
    /// How the checkpoint's actions decode.
    pub action_representation: ActionRepr,
}

/// The representation `dir`'s sidecar names; `None` without a sidecar.
pub fn read_sidecar(dir: &Path) -> Result<Option<ActionRepr>, InferError> {
    let path = dir.join(SIDECAR_FILE);
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(InferError::io(&path))?;
    let sidecar: ReprSidecar =
        serde_json::from_str(&text).map_err(|e| InferError::RepresentationSidecar {
            path: path.clone(),
            why: format!(
                "expected {{\"action_representation\": NAME}} with NAME one of {}: {e}",
                names()
            ),
        })?;
    Ok(Some(sidecar.action_representation))
}

/// Write `repr` as `dir`'s sidecar.
pub fn write_sidecar(dir: &Path, repr: ActionRepr) -> Result<(), InferError> {
    let path = dir.join(SIDECAR_FILE);
    let sidecar = ReprSidecar {
        action_representation: repr,
    };
    let text = serde_json::to_string_pretty(&sidecar)
        .map_err(|e| InferError::Usage(format!("{}: {e}", path.display())))?;
    zm_core::atomic::write_bytes(&path, (text + "\n").as_bytes()).map_err(InferError::io(&path))
}

/// The representation a LeRobot checkpoint in `dir` decodes with: the caller's `given`, or the
/// sidecar's; both agreeing when both are there. Neither is refused rather than guessed: every
/// representation decodes any action vector into some pose, so a wrong guess fails silently.
pub fn lerobot_representation(
    dir: &Path,
    given: Option<ActionRepr>,
) -> Result<ActionRepr, InferError> {
    match (given, read_sidecar(dir)?) {
        (Some(given), Some(recorded)) if given != recorded => {
            Err(InferError::RepresentationSidecar {
                path: dir.join(SIDECAR_FILE),
                why: format!(
                    "records {}, but {} was asked for",
                    recorded.name(),
                    given.name()
                ),
            })
        }
        (Some(repr), _) | (None, Some(repr)) => Ok(repr),
        (None, None) => Err(InferError::MissingRepresentation {
            dir: dir.to_owned(),
        }),
    }
}

fn names() -> String {
    ActionRepr::ALL
        .iter()
        .map(|r| r.name())
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn given_sidecar_both_and_neither() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let err = lerobot_representation(dir, None).unwrap_err();
        assert!(
            matches!(err, InferError::MissingRepresentation { .. }),
            "{err}"
        );
        let given = lerobot_representation(dir, Some(ActionRepr::AbsTAbsO)).unwrap();
        assert_eq!(given, ActionRepr::AbsTAbsO);

        write_sidecar(dir, ActionRepr::ZeromimicEuler).unwrap();
        let text = std::fs::read_to_string(dir.join(SIDECAR_FILE)).unwrap();
        assert!(text.contains("\"zeromimic-euler\""), "{text}");
        assert_eq!(
            lerobot_representation(dir, None).unwrap(),
            ActionRepr::ZeromimicEuler
        );
        let agree = lerobot_representation(dir, Some(ActionRepr::ZeromimicEuler)).unwrap();
        assert_eq!(agree, ActionRepr::ZeromimicEuler);
        let err = lerobot_representation(dir, Some(ActionRepr::RelTRelO)).unwrap_err();
        assert!(
            matches!(err, InferError::RepresentationSidecar { .. })
                && err.to_string().contains("zeromimic-euler"),
            "{err}"
        );

        std::fs::write(
            dir.join(SIDECAR_FILE),
            r#"{"action_representation": "rel"}"#,
        )
        .unwrap();
        let err = lerobot_representation(dir, None).unwrap_err();
        assert!(
            matches!(err, InferError::RepresentationSidecar { .. })
                && err.to_string().contains("relT+relO"),
            "{err}"
        );
    }
}
