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

/// Writes `bytes` to `path` atomically (see the module docs). An existing target keeps its
/// permissions; a target that is a symbolic link is replaced through the link (its target file
/// is written, the link stays).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let target = match fs::canonicalize(path) {
        Ok(p) => p,
        Err(_) => path.to_path_buf(), // a new file (or a dangling link, written as a new file)
    };
    let tmp = temporary_beside(&target)?;
    let written = (|| -> std::io::Result<()> {
        let mut f: File = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        if let Ok(meta) = fs::metadata(&target) {
            f.set_permissions(meta.permissions())?;
        }
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, &target)?;
        // the rename itself reaches the disk with the directory's entry
        if let Some(dir) = target.parent().filter(|d| !d.as_os_str().is_empty()) {
            if let Ok(d) = File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    })();
    written.map_err(|e| {
        let _ = fs::remove_file(&tmp);
        Error::io(path, "cannot write the file", &e)
    })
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
}
