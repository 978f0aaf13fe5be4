//! The one way mvtap writes a file: into a temporary file beside the
//! target, renamed over it only once everything is written and flushed.
//! A failed or interrupted write never leaves a truncated file and never
//! destroys the result an earlier run left there; the temporary file is
//! removed when the write fails.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Component, Path, PathBuf};

/// A file being written; it replaces its target only at [`commit`].
///
/// [`commit`]: AtomicFile::commit
pub struct AtomicFile {
    target: PathBuf,
    temp: tempfile::NamedTempFile,
}

impl AtomicFile {
    /// A temporary file in `target`'s folder (hidden, named after it).
    pub fn create(target: &Path) -> std::io::Result<Self> {
        let dir = match target.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        let name = target
            .file_name()
            .ok_or_else(|| std::io::Error::other("the output path names no file"))?;
        let prefix = format!(".{}.", name.to_string_lossy());
        let mut builder = tempfile::Builder::new();
        builder.prefix(&prefix).suffix(".tmp");
        // A temporary file is private (0600) by default; the result gets the
        // mode a plain `File::create` would give it: an existing target's,
        // or 0666 less the umask.
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            builder.permissions(match std::fs::metadata(target) {
                Ok(m) if m.is_file() => m.permissions(),
                _ => std::fs::Permissions::from_mode(0o666),
            });
        }
        let temp = builder.tempfile_in(dir)?;
        Ok(Self {
            target: target.to_path_buf(),
            temp,
        })
    }

    /// The temporary file, to write into.
    pub fn file(&mut self) -> &mut File {
        self.temp.as_file_mut()
    }

    /// The temporary file's handle and path (ownership of the file moves
    /// to the caller; [`AtomicPath::commit`] renames it).
    pub fn into_parts(self) -> (File, AtomicPath) {
        let (file, path) = self.temp.into_parts();
        (
            file,
            AtomicPath {
                target: self.target,
                temp: path,
            },
        )
    }

    /// Flushes the data to disk and renames the file over the target.
    pub fn commit(self) -> std::io::Result<()> {
        self.temp.as_file().sync_all()?;
        self.temp
            .persist(&self.target)
            .map(drop)
            .map_err(|e| e.error)
    }
}

/// The path half of an [`AtomicFile`] whose handle was taken: removed when
/// dropped uncommitted.
pub struct AtomicPath {
    target: PathBuf,
    temp: tempfile::TempPath,
}

impl AtomicPath {
    /// Renames the (already flushed and closed) temporary file over the
    /// target.
    pub fn commit(self) -> std::io::Result<()> {
        self.temp.persist(&self.target).map_err(|e| e.error)
    }
}

/// Writes `target` through `write` (given a buffered writer on a
/// temporary file) and renames it into place when `write` succeeded.
pub fn write_atomic(
    target: &Path,
    write: impl FnOnce(&mut BufWriter<&mut File>) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let mut out = AtomicFile::create(target)?;
    {
        let mut w = BufWriter::new(out.file());
        write(&mut w)?;
        w.flush()?;
    }
    out.commit()
}

/// Writes `target` through `write`, which is given the path of a
/// temporary file beside it to write (for writers that open the file
/// themselves); the file is flushed to disk and renamed into place when
/// `write` succeeded, and removed when it failed.
pub fn write_atomic_path(
    target: &Path,
    write: impl FnOnce(&Path) -> std::io::Result<()>,
) -> std::io::Result<()> {
    // The handle is closed at the end of this statement (`_` binds
    // nothing), before `write` opens the path itself.
    let (_, path) = AtomicFile::create(target)?.into_parts();
    write(&path.temp)?;
    File::open(&path.temp)?.sync_all()?;
    path.commit()
}

/// `dir` joined with a file name made from a view name and an extension:
/// the one rule by which a view's name becomes a path. The name must be a
/// single ordinary path component (no separators, not `.` or `..`, not
/// empty, no NUL), so that nothing is ever written outside `dir`.
pub fn join_view_name(dir: &Path, name: &str, extension: &str) -> Result<PathBuf, String> {
    let file = if extension.is_empty() {
        name.to_string()
    } else {
        format!("{name}.{extension}")
    };
    let mut parts = Path::new(&file).components();
    let single = matches!(
        (parts.next(), parts.next()),
        (Some(Component::Normal(_)), None)
    );
    if !single || name.is_empty() || name.contains(['/', '\\', '\0']) || name == "." || name == ".."
    {
        return Err(format!(
            "the view name {name:?} cannot name a file in {} (it must be one plain file name)",
            dir.display()
        ));
    }
    Ok(dir.join(file))
}

/// `p` made absolute with links resolved; a file not yet there keeps its
/// name under its resolved folder.
fn resolved(p: &Path) -> Option<PathBuf> {
    if let Ok(c) = p.canonicalize() {
        return Some(c);
    }
    let parent = match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    Some(parent.canonicalize().ok()?.join(p.file_name()?))
}

/// Whether `a` and `b` name the same file or folder (after resolving `.`,
/// `..` and links).
pub fn same_path(a: &Path, b: &Path) -> bool {
    matches!((resolved(a), resolved(b)), (Some(a), Some(b)) if a == b)
}

/// Whether `inner` is `dir` or lies somewhere inside it.
pub fn is_within(inner: &Path, dir: &Path) -> bool {
    matches!((resolved(inner), resolved(dir)), (Some(i), Some(d)) if i.starts_with(&d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_keeps_the_old_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.csv");
        std::fs::write(&target, "old").unwrap();
        let e = write_atomic(&target, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("disk full"))
        })
        .unwrap_err();
        assert_eq!(e.to_string(), "disk full");
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        write_atomic(&target, |w| w.write_all(b"new")).unwrap();
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "new");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_writer_given_the_temporary_path_replaces_the_target_only_on_success() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("w.safetensors");
        std::fs::write(&target, "old").unwrap();
        let e = write_atomic_path(&target, |p| {
            std::fs::write(p, "half")?;
            Err(std::io::Error::other("serialiser failed"))
        })
        .unwrap_err();
        assert_eq!(e.to_string(), "serialiser failed");
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        write_atomic_path(&target, |p| std::fs::write(p, "new")).unwrap();
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "new");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[cfg(unix)]
    #[test]
    fn a_result_gets_the_mode_a_plain_create_would_give_it() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let plain = dir.path().join("plain.csv");
        std::fs::write(&plain, "x").unwrap();
        let fresh = dir.path().join("fresh.csv");
        write_atomic(&fresh, |w| w.write_all(b"x")).unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&fresh), mode(&plain));
        std::fs::set_permissions(&plain, std::fs::Permissions::from_mode(0o640)).unwrap();
        write_atomic(&plain, |w| w.write_all(b"y")).unwrap();
        assert_eq!(mode(&plain), 0o640);
    }

    #[test]
    fn view_names_join_as_one_file_name() {
        let d = Path::new("/tmp/o");
        assert_eq!(
            join_view_name(d, "cam0", "mp4").unwrap(),
            d.join("cam0.mp4")
        );
        assert_eq!(join_view_name(d, "cam0", "").unwrap(), d.join("cam0"));
        for bad in ["..", ".", "", "a/b", "/etc", "a\\b", "x\0"] {
            assert!(join_view_name(d, bad, "mp4").is_err(), "{bad:?}");
        }
    }

    #[test]
    fn an_output_equal_to_an_input_is_recognised() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("in.npz");
        std::fs::write(&f, "x").unwrap();
        let dotted = dir.path().join(".").join("in.npz");
        assert!(same_path(&dotted, &f));
        assert!(is_within(&f, dir.path()));
        assert!(!is_within(dir.path(), &f));
        assert!(!same_path(&dir.path().join("new.npz"), &f));
    }
}
