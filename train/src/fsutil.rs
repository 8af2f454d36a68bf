//! Writes that a SIGKILL at any instant cannot leave half done: a file is written beside its
//! target and renamed over it; a directory is filled beside its target and swapped in through
//! a `.NAME.prev` aside, which [`recover_dir`] restores if the kill fell between the two
//! renames.

use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` through a temporary sibling and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = sibling(path, "tmp");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

/// A fresh hidden path next to `path`: `.NAME.TAG-PID-NANOS`.
pub fn sibling(path: &Path, tag: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    parent(path).join(format!(".{name}.{tag}-{}-{nanos}", std::process::id()))
}

fn parent(path: &Path) -> &Path {
    path.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// Where the previous version of `dir` waits while the new one is renamed in.
pub fn aside(dir: &Path) -> PathBuf {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    parent(dir).join(format!(".{name}.prev"))
}

/// Fills a temporary sibling of `dir` with `fill`, then swaps it in.
pub fn write_dir_atomic<E>(dir: &Path, fill: impl FnOnce(&Path) -> Result<(), E>) -> Result<(), E>
where
    E: From<std::io::Error>,
{
    let tmp = sibling(dir, "tmp");
    if let Err(e) = fill(&tmp) {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    let prev = aside(dir);
    if prev.exists() {
        std::fs::remove_dir_all(&prev)?;
    }
    if dir.exists() {
        std::fs::rename(dir, &prev)?;
    }
    std::fs::rename(&tmp, dir)?;
    if prev.exists() {
        std::fs::remove_dir_all(&prev)?;
    }
    Ok(())
}

/// After a kill: puts a complete aside copy back when `dir` itself is missing, drops a stale
/// aside otherwise, and removes half-filled temporaries in `dir`'s parent.
pub fn recover_dir(dir: &Path) -> std::io::Result<()> {
    let prev = aside(dir);
    if !dir.exists() && prev.exists() {
        std::fs::rename(&prev, dir)?;
    } else if prev.exists() {
        std::fs::remove_dir_all(&prev)?;
    }
    let Ok(entries) = std::fs::read_dir(parent(dir)) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let ours = std::process::id().to_string();
        // Temporaries of this module and of the model crate's checkpoint writer.
        let stale = name.starts_with('.')
            && (name.contains(".tmp-") || name.contains(".old-"))
            && !name.contains(&format!("-{ours}-"));
        if stale {
            let path = entry.path();
            let _ = if path.is_dir() {
                std::fs::remove_dir_all(&path)
            } else {
                std::fs::remove_file(&path)
            };
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_directory_is_replaced_whole() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("last");
        for v in ["1", "2"] {
            write_dir_atomic::<std::io::Error>(&dir, |tmp| {
                std::fs::create_dir_all(tmp)?;
                std::fs::write(tmp.join("v"), v)
            })
            .unwrap();
            assert_eq!(std::fs::read_to_string(dir.join("v")).unwrap(), v);
        }
        assert_eq!(
            std::fs::read_dir(root.path()).unwrap().count(),
            1,
            "no temporaries left"
        );
    }

    #[test]
    fn a_kill_between_the_renames_is_recovered() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("last");
        let prev = aside(&dir);
        std::fs::create_dir_all(&prev).unwrap();
        std::fs::write(prev.join("v"), "old").unwrap();
        let stale = root.path().join(".last.tmp-1-2");
        std::fs::create_dir_all(&stale).unwrap();
        recover_dir(&dir).unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("v")).unwrap(), "old");
        assert!(!stale.exists() && !prev.exists());
    }

    #[test]
    fn a_failed_fill_leaves_the_old_directory() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("d");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("v"), "kept").unwrap();
        let r = write_dir_atomic::<std::io::Error>(&dir, |tmp| {
            std::fs::create_dir_all(tmp)?;
            Err(std::io::Error::other("boom"))
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read_to_string(dir.join("v")).unwrap(), "kept");
    }
}
