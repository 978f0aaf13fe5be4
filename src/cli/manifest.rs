//! `mvtap track --manifest FILE --shard I/N`: many clips from a clip list,
//! split between processes by a scheduler (a Slurm array, a Kubernetes
//! Indexed Job): shard I of N tracks clips I, I+N, I+2N, ... of the list.
//!
//! The manifest has one clip per line: a scene `.npz` (as `--input`) or
//! frames (a folder or video file, as `--video`); blank lines and lines
//! starting with `#` are skipped, relative paths are relative to the
//! manifest's folder. `--output`, `--queries` and `--cameras` may name
//! `{clip}` (the clip's file stem or folder name) and `{path}` (its path);
//! every other flag applies to every clip.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use clap::Args;

use super::track::TrackArgs;

/// The clip-list flags of `mvtap track`.
#[derive(Args, Debug, Clone, Default)]
pub struct ManifestArgs {
    /// A clip list instead of --input / --video: one scene .npz, frame
    /// folder or video file per line (`#` comments; relative to the
    /// manifest's folder). --output must name `{clip}` (the clip's stem);
    /// --output, --queries and --cameras may name `{path}` (its path).
    #[arg(long, conflicts_with_all = ["input", "video"])]
    pub manifest: Option<PathBuf>,
    /// I/N: track clips I, I+N, I+2N, ... of the manifest (0 <= I < N)
    /// [default: SLURM_ARRAY_TASK_ID (less SLURM_ARRAY_TASK_MIN) of
    /// SLURM_ARRAY_TASK_COUNT, or JOB_COMPLETION_INDEX of --shards; else
    /// every clip].
    #[arg(long, requires = "manifest")]
    pub shard: Option<Shard>,
    /// N, the number of shards, when the index comes from the environment
    /// (a Kubernetes Indexed Job's JOB_COMPLETION_INDEX sets no count).
    #[arg(long, requires = "manifest", conflicts_with = "shard")]
    pub shards: Option<usize>,
}

/// Shard `index` of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// I, 0-based.
    pub index: usize,
    /// N.
    pub count: usize,
}

impl Shard {
    fn new(index: usize, count: usize, from: &str) -> Result<Self, String> {
        if count == 0 || index >= count {
            return Err(format!(
                "{from}: shard {index} of {count}: needs 0 <= I < N (I is 0-based)"
            ));
        }
        Ok(Self { index, count })
    }
}

impl FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let parsed = s
            .split_once('/')
            .and_then(|(i, n)| Some((i.trim().parse().ok()?, n.trim().parse().ok()?)));
        let Some((i, n)) = parsed else {
            return Err(format!("expected I/N (e.g. 0/4), got {s:?}"));
        };
        Shard::new(i, n, "--shard")
    }
}

/// This process's shard: `--shard`, else the scheduler's variables (read
/// through `env`), else every clip.
pub fn resolve_shard(
    args: &ManifestArgs,
    env: impl Fn(&str) -> Option<String>,
) -> Result<Shard, String> {
    if let Some(s) = args.shard {
        return Ok(s);
    }
    let number = |name: &str| -> Result<Option<usize>, String> {
        env(name)
            .map(|v| {
                v.trim()
                    .parse::<usize>()
                    .map_err(|_| format!("{name}={v:?} is not a non-negative integer"))
            })
            .transpose()
    };
    if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
        let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
        let Some(index) = id.checked_sub(min) else {
            return Err(format!(
                "SLURM_ARRAY_TASK_ID={id} is below SLURM_ARRAY_TASK_MIN={min}"
            ));
        };
        let Some(count) = args.shards.or(number("SLURM_ARRAY_TASK_COUNT")?) else {
            return Err(
                "SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not: give --shards N"
                    .into(),
            );
        };
        return Shard::new(index, count, "SLURM_ARRAY_TASK_ID");
    }
    if let Some(index) = number("JOB_COMPLETION_INDEX")? {
        let Some(count) = args.shards else {
            return Err(
                "JOB_COMPLETION_INDEX is set: give --shards N (the Job's completions)".into(),
            );
        };
        return Shard::new(index, count, "JOB_COMPLETION_INDEX");
    }
    if let Some(n) = args.shards {
        return Err(format!(
            "--shards {n}: no shard index in the environment (SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX); give --shard I/{n}"
        ));
    }
    Ok(Shard { index: 0, count: 1 })
}

/// One clip of the manifest.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Clip {
    /// Its path (relative paths joined to the manifest's folder).
    pub path: PathBuf,
    /// Its name: the file stem or folder name (what `{clip}` becomes).
    pub name: String,
}

/// Reads the clip list; errors name the manifest and the line.
pub fn read_manifest(path: &Path) -> Result<Vec<Clip>, String> {
    let text =
        std::fs::read_to_string(path).map_err(|e| format!("--manifest {}: {e}", path.display()))?;
    let base = path.parent().unwrap_or(Path::new(""));
    let mut clips: Vec<Clip> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let clip_path = base.join(line);
        let name = clip_path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        if name.is_empty() {
            return Err(format!(
                "--manifest {}:{}: {line:?} names no file or folder",
                path.display(),
                i + 1
            ));
        }
        if let Some(other) = clips.iter().find(|c| c.name == name) {
            return Err(format!(
                "--manifest {}:{}: clip {line:?} has the name {name:?} of clip {}: their outputs would overwrite each other",
                path.display(),
                i + 1,
                other.path.display()
            ));
        }
        clips.push(Clip {
            path: clip_path,
            name,
        });
    }
    if clips.is_empty() {
        return Err(format!("--manifest {}: lists no clips", path.display()));
    }
    Ok(clips)
}

/// `template` with `{clip}` and `{path}` replaced for `clip`.
fn fill(template: &Path, clip: &Clip) -> PathBuf {
    PathBuf::from(
        template
            .to_string_lossy()
            .replace("{clip}", &clip.name)
            .replace("{path}", &clip.path.to_string_lossy()),
    )
}

/// The arguments of one clip's run: the clip as --input (a .npz) or
/// --video, the templates filled in.
pub fn clip_args(args: &TrackArgs, clip: &Clip) -> TrackArgs {
    let mut a = args.clone();
    a.manifest = ManifestArgs::default();
    let is_npz = clip
        .path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npz"));
    if is_npz {
        a.input = Some(clip.path.clone());
        a.frames.video = Vec::new();
    } else {
        a.input = None;
        a.frames.video = vec![clip.path.clone()];
    }
    a.output = fill(&args.output, clip);
    a.inputs.queries = args.inputs.queries.as_deref().map(|q| fill(q, clip));
    a.inputs.cameras = args.inputs.cameras.as_deref().map(|c| fill(c, clip));
    a
}

/// Tracks this shard's clips one after another (a failed clip does not
/// stop the others; the run fails at the end naming every failed clip).
pub fn run(args: TrackArgs) -> Result<(), String> {
    let Some(manifest) = &args.manifest.manifest else {
        return Err("internal: manifest::run without --manifest".into());
    };
    let shard = resolve_shard(&args.manifest, |k| std::env::var(k).ok())?;
    let clips = read_manifest(manifest)?;
    if !args.output.to_string_lossy().contains("{clip}") {
        return Err(format!(
            "--output {} must name {{clip}} with --manifest (e.g. results/{{clip}}.npz), so that each clip has its own file",
            args.output.display()
        ));
    }
    let mine: Vec<&Clip> = clips
        .iter()
        .skip(shard.index)
        .step_by(shard.count)
        .collect();
    eprintln!(
        "shard {}/{}: {} of {} clips",
        shard.index,
        shard.count,
        mine.len(),
        clips.len()
    );
    let mut failed = Vec::new();
    for clip in mine {
        let a = clip_args(&args, clip);
        let output = a.output.clone();
        if let Some(dir) = output.parent().filter(|d| !d.as_os_str().is_empty()) {
            if let Err(e) = std::fs::create_dir_all(dir) {
                failed.push(format!("{}: creating {}: {e}", clip.name, dir.display()));
                continue;
            }
        }
        match super::track::run(a) {
            Ok(()) => eprintln!("{}: {}", clip.name, output.display()),
            Err(e) => {
                eprintln!("{}: failed: {e}", clip.name);
                failed.push(format!("{}: {e}", clip.name));
            }
        }
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "{} clip(s) of shard {}/{} failed: {}",
            failed.len(),
            shard.index,
            shard.count,
            failed.join("; ")
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| {
            vars.iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn shards_come_from_the_flag_or_the_scheduler() {
        let none = ManifestArgs::default();
        assert_eq!(
            resolve_shard(&none, env(&[])).unwrap(),
            Shard { index: 0, count: 1 }
        );
        let slurm = [
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ];
        assert_eq!(
            resolve_shard(&none, env(&slurm)).unwrap(),
            Shard { index: 2, count: 4 }
        );
        let explicit = ManifestArgs {
            shard: Some("1/2".parse().unwrap()),
            ..Default::default()
        };
        assert_eq!(
            resolve_shard(&explicit, env(&slurm)).unwrap(),
            Shard { index: 1, count: 2 }
        );
        let k8s = [("JOB_COMPLETION_INDEX", "5")];
        let e = resolve_shard(&none, env(&k8s)).unwrap_err();
        assert!(e.contains("--shards"), "{e}");
        let counted = ManifestArgs {
            shards: Some(6),
            ..Default::default()
        };
        assert_eq!(
            resolve_shard(&counted, env(&k8s)).unwrap(),
            Shard { index: 5, count: 6 }
        );
        let e = resolve_shard(&counted, env(&[("JOB_COMPLETION_INDEX", "6")])).unwrap_err();
        assert!(e.contains("0 <= I < N"), "{e}");
        assert!(resolve_shard(&counted, env(&[])).is_err());
        assert!(resolve_shard(&none, env(&[("JOB_COMPLETION_INDEX", "x")])).is_err());
        for bad in ["2/2", "1", "a/b", "0/0", "-1/3"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn manifests_are_read_relative_and_checked() {
        let dir = std::env::temp_dir().join(format!("mvtap-manifest-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let m = dir.join("clips.txt");
        std::fs::write(&m, "# clips\na.npz\n\n  sub/b  \n/abs/c.npz\n").unwrap();
        let clips = read_manifest(&m).unwrap();
        let names: Vec<&str> = clips.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["a", "b", "c"]);
        assert_eq!(clips[0].path, dir.join("a.npz"));
        assert_eq!(clips[1].path, dir.join("sub/b"));
        assert_eq!(clips[2].path, PathBuf::from("/abs/c.npz"));
        assert_eq!(
            fill(Path::new("out/{clip}.csv"), &clips[1]),
            PathBuf::from("out/b.csv")
        );
        std::fs::write(&m, "x/a.npz\ny/a.npz\n").unwrap();
        let e = read_manifest(&m).unwrap_err();
        assert!(e.contains(":2:") && e.contains("overwrite"), "{e}");
        std::fs::write(&m, "# nothing\n").unwrap();
        assert!(read_manifest(&m).unwrap_err().contains("no clips"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
