//! Writes that a reader never sees half done and a SIGKILL at any instant cannot leave broken:
//! the one place the project writes files and directories atomically.
//!
//! - A file is written to a temporary sibling (same folder, so same file system), flushed to
//!   disk, and renamed over its target ([`write_atomically`], [`write_bytes`]).
//! - A directory is filled beside its target, its files flushed to disk ([`sync_tree`]), and
//!   swapped in through a `.NAME.prev` aside
//!   ([`write_dir_atomic`], [`replace_dir`]); [`recover_dir`] restores the aside if a kill fell
//!   between the two renames, and clears temporaries that a killed writer left.
//!
//! Each rename is followed by an fsync of the folder, so the new name survives a power cut.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::string::{String, ToString};

/// Writes `path` through `fill`, atomically. On any error the target is left untouched.
pub fn write_atomically(
    path: &Path,
    fill: impl FnOnce(&mut BufWriter<File>) -> io::Result<()>,
) -> io::Result<()> {
    let dir = parent(path);
    let temp = tempfile::Builder::new()
        .prefix(&format_hidden(path, "tmp"))
        .tempfile_in(dir)?;
    let mut writer = BufWriter::new(temp.reopen()?);
    fill(&mut writer)?;
    writer.flush()?;
    writer.get_ref().sync_all()?;
    drop(writer);
    temp.persist(path).map_err(|e| e.error)?;
    sync_dir(dir);
    Ok(())
}

/// Writes `bytes` to `path` atomically (see [`write_atomically`]).
pub fn write_bytes(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_atomically(path, |w| w.write_all(bytes))
}

/// Moves the file `tmp`, written in full by a writer that streamed into it over time (an
/// episode log, filled for minutes rather than in one call as [`write_atomically`] does), to
/// `path`: syncs its data, renames it over `path` and syncs the folder, so the new name and
/// its content survive a power cut. `tmp` should be a [`sibling`] of `path`, on the same file
/// system.
pub fn publish(tmp: &Path, path: &Path) -> io::Result<()> {
    File::open(tmp)?.sync_all()?;
    std::fs::rename(tmp, path)?;
    sync_dir(parent(path));
    Ok(())
}

/// A fresh hidden path next to `path`: `.NAME.TAG-PID-NANOS`.
pub fn sibling(path: &Path, tag: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    parent(path).join(std::format!(
        "{}-{}-{nanos}",
        format_hidden(path, tag),
        std::process::id()
    ))
}

/// Where the previous version of `dir` waits while the new one is renamed in.
pub fn aside(dir: &Path) -> PathBuf {
    parent(dir).join(std::format!(".{}.prev", file_name(dir)))
}

/// Fills a temporary sibling of `dir` with `fill`, then swaps it in ([`replace_dir`]). On an
/// error the temporary is removed and `dir` is left as it was.
pub fn write_dir_atomic<E>(dir: &Path, fill: impl FnOnce(&Path) -> Result<(), E>) -> Result<(), E>
where
    E: From<io::Error>,
{
    let tmp = sibling(dir, "tmp");
    if let Err(e) = fill(&tmp) {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    sync_tree(&tmp)
        .and_then(|()| replace_dir(&tmp, dir))
        .map_err(|e| {
            let _ = std::fs::remove_dir_all(&tmp);
            E::from(e)
        })
}

/// Flushes every file under `dir` to disk, then the folders' entries, so a directory about to
/// be renamed into place holds its data and not only its names after a power cut. Call it on a
/// staging directory before [`replace_dir`]; [`write_dir_atomic`] does.
pub fn sync_tree(dir: &Path) -> io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            sync_tree(&path)?;
        } else {
            File::open(&path)?.sync_all()?;
        }
    }
    sync_dir(dir);
    Ok(())
}

/// Moves the complete directory `staging` to `dir`. An existing `dir` is first renamed to its
/// [`aside`] and deleted after the swap (or put back if the swap fails), so at every instant
/// one complete version sits at `dir` or at its aside.
pub fn replace_dir(staging: &Path, dir: &Path) -> io::Result<()> {
    let prev = aside(dir);
    if prev.exists() {
        std::fs::remove_dir_all(&prev)?;
    }
    let had_old = dir.exists();
    if had_old {
        std::fs::rename(dir, &prev)?;
    }
    if let Err(e) = std::fs::rename(staging, dir) {
        if had_old {
            let _ = std::fs::rename(&prev, dir);
        }
        return Err(e);
    }
    sync_dir(parent(dir));
    if had_old {
        std::fs::remove_dir_all(&prev)?;
    }
    Ok(())
}

/// After a kill: puts a complete aside copy back when `dir` itself is missing, drops a stale
/// aside otherwise, and removes half-written temporaries of other processes in `dir`'s folder.
pub fn recover_dir(dir: &Path) -> io::Result<()> {
    let prev = aside(dir);
    if !dir.exists() && prev.exists() {
        std::fs::rename(&prev, dir)?;
    } else if prev.exists() {
        std::fs::remove_dir_all(&prev)?;
    }
    let Ok(entries) = std::fs::read_dir(parent(dir)) else {
        return Ok(());
    };
    let ours = std::format!("-{}-", std::process::id());
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let stale = name.starts_with('.') && name.contains(".tmp") && !name.contains(&ours);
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

fn parent(path: &Path) -> &Path {
    path.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// `.NAME.TAG`: hidden, and named for what it will become.
fn format_hidden(path: &Path, tag: &str) -> String {
    let mut s = String::from(".");
    s.push_str(&file_name(path));
    s.push('.');
    s.push_str(tag);
    s.to_string()
}

/// Flushes a folder's entries, so a rename in it survives a power cut. Best effort: some file
/// systems refuse to open a folder for syncing, and the data itself is already on disk.
fn sync_dir(dir: &Path) {
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_leaves_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.txt");
        write_bytes(&path, b"first").unwrap();
        let failed = write_atomically(&path, |w| {
            w.write_all(b"partial")?;
            Err(io::Error::other("stopped halfway"))
        });
        assert!(failed.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"first");
        let leftovers = std::fs::read_dir(dir.path()).unwrap().count();
        assert_eq!(leftovers, 1, "the temporary file is removed");
    }

    #[test]
    fn a_published_file_replaces_its_target_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log.mcap");
        std::fs::write(&path, "old").unwrap();
        let tmp = sibling(&path, "tmp");
        std::fs::write(&tmp, "new").unwrap();
        publish(&tmp, &path).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        assert!(
            publish(&tmp, &path).is_err(),
            "a missing temporary is an error"
        );
    }

    #[test]
    fn a_directory_is_replaced_whole() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("last");
        for v in ["1", "2"] {
            write_dir_atomic::<io::Error>(&dir, |tmp| {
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
        let stale_file = root.path().join(".loss.png.tmpXyZ12");
        std::fs::write(&stale_file, "half").unwrap();
        recover_dir(&dir).unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("v")).unwrap(), "old");
        assert!(!stale.exists() && !prev.exists() && !stale_file.exists());
    }

    #[test]
    fn a_failed_fill_leaves_the_old_directory() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("d");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("v"), "kept").unwrap();
        let r = write_dir_atomic::<io::Error>(&dir, |tmp| {
            std::fs::create_dir_all(tmp)?;
            Err(io::Error::other("boom"))
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read_to_string(dir.join("v")).unwrap(), "kept");
        assert_eq!(std::fs::read_dir(root.path()).unwrap().count(), 1);
    }
}
