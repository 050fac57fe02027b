//! Writing a file so that nothing the user has is lost: the content goes to a temporary file in
//! the target's directory, is flushed to disk, and replaces the target by one rename. A kill or
//! a crash at any moment leaves the old file or the new one, never a mix; a failed write leaves
//! the target untouched and removes its temporary file.

use crate::{Error, Result};
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// `.NAME.loopsieve-PID-N.tmp` beside `path` (hidden, and unique within and across processes).
fn temporary_beside(path: &Path) -> Result<PathBuf> {
    let name = path.file_name().ok_or_else(|| Error::Io {
        path: path.display().to_string(),
        message: "not a file name; expected the path of a file to write".into(),
        kind: std::io::ErrorKind::InvalidInput,
        errno: None,
    })?;
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = format!(
        ".{}.loopsieve-{}-{n}.tmp",
        name.to_string_lossy(),
        std::process::id()
    );
    Ok(path.with_file_name(tmp))
}

/// Removes the temporary files that writers of `target` killed before their rename left beside
/// it (`.NAME.loopsieve-PID-N.tmp` whose process no longer runs). Only where a process can be
/// looked up (Linux `/proc`); elsewhere they stay, hidden and harmless.
fn remove_stale_temporaries(target: &Path) {
    if !cfg!(target_os = "linux") || !Path::new("/proc/self").exists() {
        return;
    }
    let (Some(dir), Some(name)) = (target.parent(), target.file_name()) else {
        return;
    };
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let prefix = format!(".{}.loopsieve-", name.to_string_lossy());
    let Ok(entries) = fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let file = entry.file_name();
        let file = file.to_string_lossy();
        let Some(rest) = file.strip_prefix(&prefix).and_then(|r| r.strip_suffix(".tmp")) else {
            continue;
        };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
            let _ = fs::remove_file(entry.path());
        }
    }
}

/// Writes `bytes` to `path` atomically (see the module docs). An existing target keeps its
/// permissions; a target that is a symbolic link is replaced through the link (its target file
/// is written, the link stays). A target that exists and is not a regular file (a device such
/// as `/dev/stdout` or `/dev/full`, a FIFO) cannot be replaced and is written in place.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_all_atomic(&[(path, bytes)])
}

/// One file of [`write_all_atomic`], written but not yet in place.
enum Staged {
    /// The temporary file to rename over the target.
    Temporary { tmp: PathBuf, target: PathBuf },
    /// A device or FIFO, already written in place.
    InPlace,
}

/// Writes every `(path, bytes)` so that no target is changed unless all of them could be written:
/// each content goes to its temporary file (flushed to disk) first; only when all are written are
/// they renamed over their targets, one after the other. A failure while writing (a full disk, a
/// missing folder, a permission) leaves every target untouched and removes every temporary file.
/// What remains possible is a kill between two renames: then some targets are new and the others
/// old, each one whole.
pub fn write_all_atomic(files: &[(&Path, &[u8])]) -> Result<()> {
    let mut staged: Vec<Staged> = Vec::with_capacity(files.len());
    let discard = |staged: &[Staged]| {
        for s in staged {
            if let Staged::Temporary { tmp, .. } = s {
                let _ = fs::remove_file(tmp);
            }
        }
    };
    for &(path, bytes) in files {
        match stage(path, bytes) {
            Ok(s) => staged.push(s),
            Err(e) => {
                discard(&staged);
                return Err(e);
            }
        }
    }
    for (i, s) in staged.iter().enumerate() {
        if let Staged::Temporary { tmp, target } = s {
            if let Err(e) = fs::rename(tmp, target) {
                discard(&staged[i..]);
                return Err(Error::io(files[i].0, "cannot write the file", &e));
            }
            // the rename itself reaches the disk with the directory's entry
            if let Some(dir) = target.parent().filter(|d| !d.as_os_str().is_empty()) {
                if let Ok(d) = File::open(dir) {
                    let _ = d.sync_all();
                }
            }
        }
    }
    Ok(())
}

/// Writes `bytes` into a flushed temporary file beside `path` (or into `path` itself when it is a
/// device or a FIFO).
fn stage(path: &Path, bytes: &[u8]) -> Result<Staged> {
    let target = match fs::canonicalize(path) {
        Ok(p) => p,
        Err(_) => path.to_path_buf(), // a new file (or a dangling link, written as a new file)
    };
    let meta = fs::metadata(&target).ok();
    if meta.as_ref().is_some_and(|m| !m.is_file() && !m.is_dir()) {
        let written = OpenOptions::new()
            .write(true)
            .open(&target)
            .and_then(|mut f| f.write_all(bytes).and_then(|_| f.flush()));
        return written
            .map(|_| Staged::InPlace)
            .map_err(|e| Error::io(path, "cannot write the file", &e));
    }
    remove_stale_temporaries(&target);
    let tmp = temporary_beside(&target)?;
    let written = (|| -> std::io::Result<()> {
        let mut f: File = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        if let Some(m) = &meta {
            f.set_permissions(m.permissions())?;
        }
        f.write_all(bytes)?;
        f.sync_all()
    })();
    match written {
        Ok(()) => Ok(Staged::Temporary { tmp, target }),
        Err(e) => {
            let _ = fs::remove_file(&tmp);
            Err(Error::io(path, "cannot write the file", &e))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("loopsieve-atomic-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    fn leftovers(d: &Path) -> Vec<String> {
        fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".loopsieve-"))
            .collect()
    }

    #[test]
    fn replaces_the_target_and_leaves_no_temporary_file() {
        let d = dir("replace");
        let p = d.join("out.g2o");
        write_atomic(&p, b"first").unwrap();
        write_atomic(&p, b"second, longer").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"second, longer");
        assert!(leftovers(&d).is_empty());
        fs::remove_dir_all(&d).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn keeps_permissions_and_writes_through_links() {
        use std::os::unix::fs::{symlink, PermissionsExt};
        let d = dir("perm");
        let p = d.join("out.txt");
        fs::write(&p, b"old").unwrap();
        fs::set_permissions(&p, fs::Permissions::from_mode(0o640)).unwrap();
        let link = d.join("link.txt");
        symlink(&p, &link).unwrap();
        write_atomic(&link, b"new").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"new");
        assert!(fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
        assert_eq!(fs::metadata(&p).unwrap().permissions().mode() & 0o777, 0o640);
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_failed_write_keeps_the_target_and_names_the_cause() {
        let d = dir("fail");
        let e = write_atomic(&d.join("missing").join("x.g2o"), b"x").unwrap_err();
        match e {
            Error::Io {
                kind, ref message, ..
            } => {
                assert_eq!(kind, std::io::ErrorKind::NotFound);
                assert!(message.contains("cannot write the file"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        // a directory as the target: the rename fails, the directory and no temporary remain
        let sub = d.join("sub");
        fs::create_dir(&sub).unwrap();
        fs::write(sub.join("keep"), b"k").unwrap();
        assert!(write_atomic(&sub, b"x").is_err());
        assert!(sub.join("keep").exists());
        assert!(leftovers(&d).is_empty());
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn nothing_changes_unless_every_file_could_be_written() {
        let d = dir("all");
        let a = d.join("a.txt");
        fs::write(&a, b"old a").unwrap();
        let missing = d.join("no-such-folder").join("b.txt");
        let e = write_all_atomic(&[(a.as_path(), b"new a"), (missing.as_path(), b"new b")]).unwrap_err();
        assert!(e.to_string().contains("b.txt"), "{e}");
        assert_eq!(fs::read(&a).unwrap(), b"old a");
        assert!(leftovers(&d).is_empty());
        let b = d.join("b.txt");
        write_all_atomic(&[(a.as_path(), b"new a"), (b.as_path(), b"new b")]).unwrap();
        assert_eq!(fs::read(&a).unwrap(), b"new a");
        assert_eq!(fs::read(&b).unwrap(), b"new b");
        assert!(leftovers(&d).is_empty());
        fs::remove_dir_all(&d).unwrap();
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_device_is_written_in_place_never_replaced() {
        let full = Path::new("/dev/full");
        if !full.exists() {
            return;
        }
        let d = dir("device");
        let a = d.join("a.txt");
        let e = write_all_atomic(&[(a.as_path(), b"a"), (full, b"x")]).unwrap_err();
        assert!(matches!(e, Error::Io { errno: Some(28), .. }), "{e:?}"); // ENOSPC
        assert!(!a.exists() && leftovers(&d).is_empty());
        use std::os::unix::fs::FileTypeExt;
        assert!(fs::metadata(full).unwrap().file_type().is_char_device());
        write_atomic(Path::new("/dev/null"), b"gone").unwrap();
        assert!(fs::metadata("/dev/null").unwrap().file_type().is_char_device());
        fs::remove_dir_all(&d).unwrap();
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn temporaries_of_killed_writers_are_removed_by_the_next_write() {
        let d = dir("stale");
        let p = d.join("out.g2o");
        // a writer that no longer runs (pid beyond the kernel's maximum), one that runs (us),
        // and another file's temporary
        let dead = d.join(".out.g2o.loopsieve-4294967294-0.tmp");
        let alive = d.join(format!(".out.g2o.loopsieve-{}-99.tmp", std::process::id()));
        let other = d.join(".other.g2o.loopsieve-4294967294-0.tmp");
        for f in [&dead, &alive, &other] {
            fs::write(f, b"partial").unwrap();
        }
        write_atomic(&p, b"whole").unwrap();
        assert!(!dead.exists() && alive.exists() && other.exists());
        assert_eq!(fs::read(&p).unwrap(), b"whole");
        fs::remove_dir_all(&d).unwrap();
    }
}
