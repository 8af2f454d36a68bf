//! The fixture schema `hands.json` (converted from the ZeroMimic release's pickles), one file per
//! frame:
//!
//! ```json
//! {"left_hand":  {"is_right": 0.0, "joints": [[x,y,z] × 21], "global_orient": [[[3×3]]], "confidence": 4},
//!  "right_hand": {...},
//!  "contact_list": [{"left_hand": 3, "right_hand": -1}]}
//! ```
//!
//! A hand that was not detected has no key (or `null`). Joints are in the camera frame in metres;
//! `global_orient` is raw (left hands still mirrored). Only the first `contact_list` entry is used:
//! the release stores one entry per frame.

use std::path::Path;

use nalgebra::Matrix3;
use serde_json::{Map, Value, json};

use super::{FrameHands, Hand, JOINT_COUNT, Side, is_contact_state};
use crate::error::{ReadError, read_file};

const CONTACT_LIST: &str = "contact_list";

/// Reads one frame's `hands.json`.
pub fn read_hands_json(path: &Path) -> Result<FrameHands, ReadError> {
    let bytes = read_file(path)?;
    parse_hands_json(path, &bytes)
}

/// Parses the bytes of a `hands.json`; `path` only names the file in errors.
pub fn parse_hands_json(path: &Path, bytes: &[u8]) -> Result<FrameHands, ReadError> {
    let document: Value = serde_json::from_slice(bytes)
        .map_err(|e| ReadError::field(path, "(document)", format!("invalid JSON: {e}")))?;
    let top = document
        .as_object()
        .ok_or_else(|| ReadError::field(path, "(document)", "expected a JSON object"))?;
    let field = Fields { path };
    let (contact_left, contact_right) = field.contacts(top.get(CONTACT_LIST))?;
    Ok(FrameHands {
        left: field.hand(top, Side::Left)?,
        right: field.hand(top, Side::Right)?,
        contact_left,
        contact_right,
    })
}

/// Parsers for the fields of one file, so every error names that file.
struct Fields<'a> {
    path: &'a Path,
}

impl Fields<'_> {
    fn error(&self, field: impl Into<String>, message: impl ToString) -> ReadError {
        ReadError::field(self.path, field, message)
    }

    fn hand(&self, top: &Map<String, Value>, side: Side) -> Result<Option<Hand>, ReadError> {
        let key = side.key();
        let object = match top.get(key) {
            None | Some(Value::Null) => return Ok(None),
            Some(Value::Object(object)) => object,
            Some(_) => return Err(self.error(key, "expected an object")),
        };
        self.check_is_right(object, side)?;
        Ok(Some(Hand {
            side,
            joints: self.joints(object, key)?,
            global_orient: self.global_orient(object, key)?,
            confidence: self.number(object.get("confidence"), &format!("{key}.confidence"))?,
        }))
    }

    /// `is_right` is redundant with the key; a disagreement means a broken converter, and
    /// trusting either one silently would mirror the wrong hand.
    fn check_is_right(&self, object: &Map<String, Value>, side: Side) -> Result<(), ReadError> {
        let Some(value) = object.get("is_right") else {
            return Ok(());
        };
        let field = format!("{}.is_right", side.key());
        let is_right = match value {
            Value::Bool(b) => *b,
            _ => self.number(Some(value), &field)? > 0.5,
        };
        if is_right != (side == Side::Right) {
            return Err(self.error(
                field,
                format!("says {value} but the hand is stored as {side}"),
            ));
        }
        Ok(())
    }

    fn joints(
        &self,
        object: &Map<String, Value>,
        key: &str,
    ) -> Result<[[f64; 3]; JOINT_COUNT], ReadError> {
        let field = format!("{key}.joints");
        let rows = self.array(object.get("joints"), &field)?;
        if rows.len() != JOINT_COUNT {
            return Err(self.error(
                field,
                format!("expected {JOINT_COUNT} joints, found {}", rows.len()),
            ));
        }
        let mut joints = [[0.0; 3]; JOINT_COUNT];
        for (i, (row, joint)) in rows.iter().zip(joints.iter_mut()).enumerate() {
            *joint = self.triple(row, &format!("{field}[{i}]"))?;
        }
        Ok(joints)
    }

    /// Accepts the schema's 1×3×3 and a plain 3×3.
    fn global_orient(
        &self,
        object: &Map<String, Value>,
        key: &str,
    ) -> Result<Matrix3<f64>, ReadError> {
        let field = format!("{key}.global_orient");
        let outer = self.array(object.get("global_orient"), &field)?;
        let (rows, rows_field) = match outer {
            [single @ Value::Array(_)] => {
                (self.array(Some(single), &field)?, format!("{field}[0]"))
            }
            _ => (outer, field.clone()),
        };
        if rows.len() != 3 {
            return Err(self.error(
                field,
                format!("expected 1×3×3 or 3×3, found {} rows", rows.len()),
            ));
        }
        let mut matrix = Matrix3::zeros();
        for (r, row) in rows.iter().enumerate() {
            let [a, b, c] = self.triple(row, &format!("{rows_field}[{r}]"))?;
            matrix.set_row(r, &nalgebra::RowVector3::new(a, b, c));
        }
        Ok(matrix)
    }

    fn contacts(&self, value: Option<&Value>) -> Result<(Option<i32>, Option<i32>), ReadError> {
        let entries = match value {
            None | Some(Value::Null) => return Ok((None, None)),
            Some(v) => self.array(Some(v), CONTACT_LIST)?,
        };
        let Some(first) = entries.first() else {
            return Ok((None, None));
        };
        let field = format!("{CONTACT_LIST}[0]");
        let entry = first
            .as_object()
            .ok_or_else(|| self.error(field.as_str(), "expected an object"))?;
        Ok((
            self.contact(entry, Side::Left, &field)?,
            self.contact(entry, Side::Right, &field)?,
        ))
    }

    fn contact(
        &self,
        entry: &Map<String, Value>,
        side: Side,
        field: &str,
    ) -> Result<Option<i32>, ReadError> {
        let value = match entry.get(side.key()) {
            None | Some(Value::Null) => return Ok(None),
            Some(value) => value,
        };
        let field = format!("{field}.{}", side.key());
        let number = self.number(Some(value), &field)?;
        // Contact states are small integers; a float spelling like 3.0 is accepted.
        let state = number as i64;
        if state as f64 != number || !is_contact_state(state) {
            return Err(self.error(
                field,
                format!("expected a contact state -1..=4, got {value}"),
            ));
        }
        Ok(Some(state as i32))
    }

    fn triple(&self, value: &Value, field: &str) -> Result<[f64; 3], ReadError> {
        let items = match value.as_array() {
            Some(items) if items.len() == 3 => items,
            _ => return Err(self.error(field, "expected 3 numbers")),
        };
        let mut out = [0.0; 3];
        for (i, (item, slot)) in items.iter().zip(out.iter_mut()).enumerate() {
            *slot = self.number(Some(item), &format!("{field}[{i}]"))?;
        }
        Ok(out)
    }

    fn array<'v>(&self, value: Option<&'v Value>, field: &str) -> Result<&'v [Value], ReadError> {
        match value {
            None => Err(self.error(field, "missing")),
            Some(Value::Array(items)) => Ok(items),
            Some(_) => Err(self.error(field, "expected an array")),
        }
    }

    fn number(&self, value: Option<&Value>, field: &str) -> Result<f64, ReadError> {
        match value {
            None => Err(self.error(field, "missing")),
            Some(v) => v
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| self.error(field, format!("expected a finite number, got {v}"))),
        }
    }
}

/// Writes `hands` in the fixture schema, atomically (a temporary file in the same directory,
/// renamed over `path`), so a reader never sees half a file. Reading it back with
/// [`read_hands_json`] gives exactly `hands` again: numbers are written in their shortest
/// round-trip form and parsed with correct rounding.
pub fn write_hands_json(path: &Path, hands: &FrameHands) -> std::io::Result<()> {
    let bytes = serde_json::to_vec(&to_json(hands)?)?;
    zm_core::atomic::write_bytes(path, &bytes)
}

fn to_json(hands: &FrameHands) -> std::io::Result<Value> {
    let mut top = Map::new();
    for side in [Side::Left, Side::Right] {
        if let Some(hand) = hands.hand(side) {
            top.insert(side.key().to_owned(), hand_to_json(hand)?);
        }
    }
    let mut contacts = Map::new();
    for side in [Side::Left, Side::Right] {
        if let Some(contact) = hands.contact(side) {
            contacts.insert(side.key().to_owned(), json!(contact));
        }
    }
    if !contacts.is_empty() {
        top.insert(CONTACT_LIST.to_owned(), json!([contacts]));
    }
    Ok(Value::Object(top))
}

fn hand_to_json(hand: &Hand) -> std::io::Result<Value> {
    let finite = hand.joints.iter().flatten().all(|x| x.is_finite())
        && hand.global_orient.iter().all(|x| x.is_finite())
        && hand.confidence.is_finite();
    if !finite {
        // JSON has no NaN/inf; writing null would only fail later, far from the cause.
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{} hand has a non-finite number", hand.side),
        ));
    }
    let rows: Vec<[f64; 3]> = hand
        .global_orient
        .row_iter()
        .map(|r| [r[0], r[1], r[2]])
        .collect();
    Ok(json!({
        "is_right": if hand.side == Side::Right { 1.0 } else { 0.0 },
        "joints": hand.joints,
        "global_orient": [rows],
        "confidence": hand.confidence,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_hand(side: Side, seed: f64) -> Hand {
        let mut joints = [[0.0; 3]; JOINT_COUNT];
        for (i, joint) in joints.iter_mut().enumerate() {
            let t = seed + i as f64;
            // Irrational-looking values that need all 17 digits.
            *joint = [
                (t * 0.7).sin() / 3.0,
                (t * 1.3).cos() / 7.0,
                0.5 + t.sqrt() / 11.0,
            ];
        }
        let global_orient =
            *nalgebra::Rotation3::from_euler_angles(seed, 0.3 * seed, -0.7).matrix();
        Hand {
            side,
            joints,
            global_orient,
            confidence: seed * 3.1,
        }
    }

    #[test]
    fn write_then_read_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("frame_0000000001.json");
        let cases = [
            FrameHands {
                left: Some(sample_hand(Side::Left, 0.37)),
                right: Some(sample_hand(Side::Right, 1.91)),
                contact_left: Some(3),
                contact_right: Some(-1),
            },
            FrameHands {
                left: None,
                right: Some(sample_hand(Side::Right, 2.5)),
                contact_left: None,
                contact_right: Some(4),
            },
            FrameHands::default(),
        ];
        for hands in cases {
            write_hands_json(&path, &hands).unwrap();
            assert_eq!(read_hands_json(&path).unwrap(), hands);
        }
    }

    #[test]
    fn writing_a_nan_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut hand = sample_hand(Side::Left, 1.0);
        hand.joints[4][1] = f64::NAN;
        let hands = FrameHands {
            left: Some(hand),
            ..FrameHands::default()
        };
        assert!(write_hands_json(&dir.path().join("x.json"), &hands).is_err());
    }

    fn parse(text: &str) -> Result<FrameHands, String> {
        parse_hands_json(Path::new("hands/v/f.json"), text.as_bytes()).map_err(|e| e.to_string())
    }

    #[test]
    fn errors_name_the_file_and_the_field() {
        let joints_bad = r#"{"left_hand": {"joints": [[1,2,3],[1,2,3],[1,2,3],[1,2]],
            "global_orient": [[[1,0,0],[0,1,0],[0,0,1]]], "confidence": 1}}"#;
        let message = parse(joints_bad).unwrap_err();
        assert!(message.contains("hands/v/f.json"), "{message}");
        assert!(message.contains("left_hand.joints"), "{message}");

        let mut rows: Vec<String> = vec!["[0,0,0]".into(); JOINT_COUNT];
        rows[3] = "[0,0]".into();
        let text = format!(
            r#"{{"right_hand": {{"joints": [{}], "global_orient": [[[1,0,0],[0,1,0],[0,0,1]]], "confidence": 1}}}}"#,
            rows.join(",")
        );
        let message = parse(&text).unwrap_err();
        assert!(
            message.contains("right_hand.joints[3]': expected 3 numbers"),
            "{message}"
        );

        let message = parse(r#"{"contact_list": [{"left_hand": 7}]}"#).unwrap_err();
        assert!(message.contains("contact_list[0].left_hand"), "{message}");
        let message = parse("[1, 2").unwrap_err();
        assert!(
            message.contains("hands/v/f.json") && message.contains("invalid JSON"),
            "{message}"
        );
    }

    #[test]
    fn a_mismatched_is_right_is_an_error() {
        let rows = vec!["[0,0,0.5]"; JOINT_COUNT].join(",");
        let text = format!(
            r#"{{"left_hand": {{"is_right": 1.0, "joints": [{rows}], "global_orient": [[1,0,0],[0,1,0],[0,0,1]], "confidence": 2}}}}"#
        );
        let message = parse(&text).unwrap_err();
        assert!(message.contains("left_hand.is_right"), "{message}");
        // The same hand with is_right 0 parses, and a plain 3×3 orientation is accepted.
        let hands = parse(&text.replace("1.0", "0.0")).unwrap();
        assert_eq!(hands.left.unwrap().global_orient, Matrix3::identity());
        assert_eq!(hands.contact_left, None);
    }
}
