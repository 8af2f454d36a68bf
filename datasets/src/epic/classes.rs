//! The verb and noun class tables, `EPIC_100_verb_classes.csv` (97 rows) and
//! `EPIC_100_noun_classes.csv` (300 rows): `id,key,instances,category`, where `instances` lists
//! every narrated word folded into the class as a Python list literal.

use std::collections::HashSet;
use std::io;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::csv_table::{Row, read_rows, write_rows};
use super::pylist::{format_str_list, parse_str_list};
use crate::error::ReadError;

/// The header of both class files, in order.
pub const CLASS_COLUMNS: [&str; 4] = ["id", "key", "instances", "category"];

/// One verb or noun class.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClassEntry {
    /// The class number that `verb_class` / `noun_class` refer to.
    pub id: u32,
    /// The class name, e.g. `open` or `drawer`.
    pub key: String,
    /// Every narrated form mapped to this class, e.g. `['open', 'open-up', 'unscrew']`.
    pub instances: Vec<String>,
    /// The coarse group, e.g. `manipulate` or `furniture`.
    pub category: String,
}

/// Reads a class file. Errors name the file, the column and the line; ids must be unique.
pub fn read_classes(path: impl AsRef<Path>) -> Result<Vec<ClassEntry>, ReadError> {
    let mut seen = HashSet::new();
    read_rows(path.as_ref(), &CLASS_COLUMNS, |row| {
        let entry = parse_class(row)?;
        if !seen.insert(entry.id) {
            return Err(row.error("id", format!("class id {} appears twice", entry.id)));
        }
        Ok(entry)
    })
}

/// Writes a class file with the exact header, atomically.
/// Fails with `InvalidInput` for an empty key or an id used twice, which the reader refuses.
pub fn write_classes(path: impl AsRef<Path>, classes: &[ClassEntry]) -> io::Result<()> {
    let mut seen = HashSet::new();
    for class in classes {
        if class.key.trim().is_empty() || !seen.insert(class.id) {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("class {}: empty key or id used twice", class.id),
            ));
        }
    }
    let rows = classes.iter().map(|c| {
        vec![
            c.id.to_string(),
            c.key.clone(),
            format_str_list(&c.instances),
            c.category.clone(),
        ]
    });
    write_rows(path.as_ref(), &CLASS_COLUMNS, rows)
}

fn parse_class(row: &Row<'_>) -> Result<ClassEntry, ReadError> {
    let key = row.text("key")?;
    if key.trim().is_empty() {
        return Err(row.error("key", "empty"));
    }
    Ok(ClassEntry {
        id: row.parse("id", "a class id")?,
        key: key.to_owned(),
        instances: row.convert("instances", parse_str_list)?,
        category: row.text("category")?.to_owned(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const VERB_ROWS: &str = "\
id,key,instances,category
0,take,\"['take', 'grab', 'pick', 'get', 'pick-up']\",retrieve
1,put,\"['put', 'place', 'leave', 'put-down']\",leave
3,open,\"['open', 'open-up', 'unscrew']\",access
";

    fn write_temp(content: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("EPIC_100_verb_classes.csv");
        std::fs::write(&path, content).unwrap();
        (dir, path)
    }

    #[test]
    fn reads_and_writes_back_exactly() {
        let (dir, path) = write_temp(VERB_ROWS);
        let mut classes = read_classes(&path).unwrap();
        assert_eq!(classes.len(), 3);
        assert_eq!(classes[2].id, 3);
        assert_eq!(classes[2].instances, ["open", "open-up", "unscrew"]);
        assert_eq!(classes[0].category, "retrieve");
        classes.push(ClassEntry {
            id: 299,
            key: "chef's knife".into(),
            instances: vec!["chef's knife".into(), "knife, big".into()],
            category: "cutlery".into(),
        });
        let out = dir.path().join("out.csv");
        write_classes(&out, &classes).unwrap();
        assert_eq!(read_classes(&out).unwrap(), classes);
        assert!(
            std::fs::read_to_string(&out)
                .unwrap()
                .starts_with(VERB_ROWS)
        );
    }

    #[test]
    fn duplicate_ids_and_bad_lists_are_named() {
        for (from, to, field_name) in [
            ("\n3,open", "\n1,open", "id"),
            ("\n3,open", "\nthree,open", "id"),
            ("'unscrew']", "'unscrew'", "instances"),
            ("\n1,put,", "\n1,,", "key"),
        ] {
            let (_dir, path) = write_temp(&VERB_ROWS.replacen(from, to, 1));
            let err = read_classes(&path).unwrap_err();
            assert!(
                matches!(&err, ReadError::Field { field, .. } if field == field_name),
                "{to}: {err}"
            );
        }
    }

    #[test]
    fn unreadable_tables_are_not_written() {
        let dir = tempfile::tempdir().unwrap();
        let class = |id: u32| ClassEntry {
            id,
            key: "tap".into(),
            instances: vec![],
            category: "appliances".into(),
        };
        let err = write_classes(dir.path().join("n.csv"), &[class(1), class(1)]).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
    }

    #[test]
    fn a_missing_header_column_is_named() {
        let (_dir, path) = write_temp(&VERB_ROWS.replacen("category", "group", 1));
        let err = read_classes(&path).unwrap_err();
        assert!(err.to_string().contains("'category'"), "{err}");
    }
}
