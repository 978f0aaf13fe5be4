//! `mvtap convert` and `mvtap inspect`: PyTorch checkpoints to safetensors,
//! and a listing of any weight file.

use std::path::{Path, PathBuf};

use clap::Args;

use mvtap::checkpoint::{ConfigOverrides, Limits, OutDType, TorchCheckpoint};
use mvtap::config::{Family, ModelConfig};

/// Options that override the configuration inferred from a checkpoint.
#[derive(Args, Debug, Clone, Default)]
pub struct ConfigArgs {
    /// Model family, instead of detecting it from the tensor names.
    #[arg(long, value_parser = parse_family)]
    pub family: Option<Family>,
    /// Model resolution as HxW (e.g. 384x512), for checkpoints that do not record it.
    #[arg(long, value_parser = parse_resolution)]
    pub model_resolution: Option<[usize; 2]>,
    /// A JSON file with the whole configuration (a `ModelConfig`, or an
    /// object with it under `config`, like a fixture's case.json).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

impl ConfigArgs {
    /// The overrides these options describe.
    pub fn overrides(&self) -> Result<ConfigOverrides, String> {
        let config = match &self.config {
            Some(p) => Some(read_config(p)?),
            None => None,
        };
        Ok(ConfigOverrides {
            config,
            family: self.family,
            model_resolution: self.model_resolution,
        })
    }
}

/// Arguments of `mvtap convert`.
#[derive(Args, Debug)]
pub struct ConvertArgs {
    /// Input checkpoint (.pth, .pt, .ckpt; with --pack also .safetensors).
    pub input: PathBuf,
    /// Output .safetensors file.
    pub output: PathBuf,
    /// Element type written.
    #[arg(long, default_value = "f32", value_parser = parse_dtype)]
    pub dtype: OutDType,
    /// Write a prepacked file instead: every matrix in the layout the
    /// kernels read (GEMM panels, Winograd filters, bf16 tiles), which
    /// `mvtap track --weights` maps and uses in place (docs/benchmarks.md).
    #[arg(long, conflicts_with = "dtype")]
    pub pack: bool,
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// Arguments of `mvtap inspect`.
#[derive(Args, Debug)]
pub struct InspectArgs {
    /// A checkpoint (.pth, .pt, .ckpt) or .safetensors file.
    pub file: PathBuf,
    #[command(flatten)]
    pub config: ConfigArgs,
}

fn parse_dtype(s: &str) -> Result<OutDType, String> {
    s.parse()
}

fn parse_family(s: &str) -> Result<Family, String> {
    match s {
        "mvtap" => Ok(Family::Mvtap),
        "cotracker3_offline" | "cotracker3" => Ok(Family::Cotracker3Offline),
        other => Err(format!(
            "unknown family `{other}` (mvtap or cotracker3_offline)"
        )),
    }
}

fn parse_resolution(s: &str) -> Result<[usize; 2], String> {
    let bad = || format!("`{s}` is not HxW (e.g. 384x512)");
    let (h, w) = s.split_once(['x', 'X', ',']).ok_or_else(bad)?;
    Ok([
        h.trim().parse().map_err(|_| bad())?,
        w.trim().parse().map_err(|_| bad())?,
    ])
}

fn read_config(path: &Path) -> Result<ModelConfig, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let v = v.get("config").cloned().unwrap_or(v);
    let cfg: ModelConfig = serde_json::from_value(v)
        .map_err(|e| format!("{}: not a model configuration: {e}", path.display()))?;
    cfg.validate()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(cfg)
}

fn open_checkpoint(path: &Path) -> Result<TorchCheckpoint, String> {
    TorchCheckpoint::open(path, &Limits::default()).map_err(|e| format!("{}: {e}", path.display()))
}

/// The element type of each tensor of a safetensors file, by name, as the
/// library's reader lists them (lower case, as the file names them).
fn safetensors_dtypes(path: &Path) -> Result<std::collections::HashMap<String, String>, String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let map = mvtap::io::map_file(path).map_err(|e| err(&e))?;
    let (_, entries) = mvtap::io::safetensors::read(&map).map_err(|e| err(&e))?;
    Ok(entries
        .into_iter()
        .map(|e| (e.name, format!("{:?}", e.dtype).to_lowercase()))
        .collect())
}

/// Runs `mvtap convert`.
pub fn convert(args: ConvertArgs) -> Result<(), String> {
    let overrides = args.config.overrides()?;
    if args.pack {
        let s = super::interrupt::writing(|| {
            mvtap::checkpoint::pack_file(&args.input, &args.output, &overrides)
        })
        .map_err(|e| e.to_string())?;
        eprintln!(
            "mvtap: wrote {} packed matrices and {} plain tensors ({:.1} MB, data hash {:016x}) to {}",
            s.packed,
            s.plain,
            s.bytes as f64 / 1e6,
            s.packed_hash,
            args.output.display()
        );
        return Ok(());
    }
    let ckpt = open_checkpoint(&args.input)?;
    let cfg = ckpt.config(&overrides).map_err(|e| {
        format!(
            "{}: cannot resolve the configuration: {e} (use --family / --config)",
            args.input.display()
        )
    })?;
    let n = super::interrupt::writing(|| {
        mvtap::checkpoint::write_safetensors(&ckpt, &args.output, args.dtype, &cfg)
    })
    .map_err(|e| e.to_string())?;
    let left_out: Vec<&str> = ckpt
        .tensors()
        .iter()
        .filter(|t| !t.elem.is_float())
        .map(|t| t.name.as_str())
        .collect();
    eprintln!(
        "mvtap: wrote {n} tensors ({:?}, {} family) to {}",
        args.dtype,
        serde_json::to_value(cfg.family)
            .ok()
            .and_then(|v| v.as_str().map(str::to_owned))
            .unwrap_or_default(),
        args.output.display()
    );
    if !left_out.is_empty() {
        eprintln!(
            "mvtap: left out {} non-float tensors: {}",
            left_out.len(),
            left_out.join(", ")
        );
    }
    Ok(())
}

/// Runs `mvtap inspect`.
pub fn inspect(args: InspectArgs) -> Result<(), String> {
    let overrides = args.config.overrides()?;
    if mvtap::io::file_is_zip(&args.file).map_err(|e| format!("{}: {e}", args.file.display()))? {
        let ckpt = open_checkpoint(&args.file)?;
        println!("file: {}", args.file.display());
        println!(
            "format: torch.save zip (archive `{}`, {}-endian)",
            ckpt.archive_name(),
            if ckpt.little_endian() {
                "little"
            } else {
                "big"
            }
        );
        println!("layout: {}", ckpt.layout().describe());
        let mut params = 0usize;
        println!("tensors: {}", ckpt.tensors().len());
        for t in ckpt.tensors() {
            let n: usize = t.shape.iter().product();
            if t.elem.is_float() {
                params += n;
            }
            let note = if t.elem.is_float() {
                ""
            } else {
                "  (not a weight; left out)"
            };
            println!("  {:<60} {:<6} {:?}{note}", t.name, t.elem.name(), t.shape);
        }
        for (name, what) in ckpt.skipped() {
            println!("  {name:<60} skipped: {what}");
        }
        if ckpt.skipped_unlisted() > 0 {
            println!(
                "  ... and {} more non-tensor entries",
                ckpt.skipped_unlisted()
            );
        }
        println!("parameters: {params}");
        match ckpt.config(&overrides) {
            Ok(cfg) => println!(
                "config: {}",
                serde_json::to_string(&cfg).map_err(|e| e.to_string())?
            ),
            Err(e) => println!("config: not inferred ({e})"),
        }
        return Ok(());
    }
    let store =
        mvtap::checkpoint::load_any_with(&args.file, &overrides).map_err(|e| e.to_string())?;
    // The file lists dtypes; the store (validated above) the rest.
    let dtypes = safetensors_dtypes(&args.file)?;
    println!("file: {}", args.file.display());
    match store.packed_info() {
        Some(p) => {
            println!(
                "format: safetensors, mvtap packed (kernel layout version {}; from `{}`, hash {}; data hash {})",
                kernels::gemm::LAYOUT_VERSION,
                p.source,
                p.source_hash,
                p.packed_hash
            );
            println!("packed tensors: {}", store.packed_names().count());
        }
        None => println!("format: safetensors"),
    }
    println!("tensors: {}", store.len());
    let mut params = 0usize;
    for name in store.names() {
        let shape = store
            .get(name)
            .map(|t| t.shape().to_vec())
            .unwrap_or_default();
        params += shape.iter().product::<usize>();
        let dtype = dtypes.get(name).map_or("?", String::as_str);
        println!("  {name:<60} {dtype:<6} {shape:?}");
    }
    println!("parameters: {params}");
    let source = if store.stored_config().is_some() {
        ""
    } else {
        " (inferred)"
    };
    match store.config() {
        Ok(cfg) => println!(
            "config{source}: {}",
            serde_json::to_string(&cfg).map_err(|e| e.to_string())?
        ),
        Err(e) => println!("config: not inferred ({e})"),
    }
    Ok(())
}
