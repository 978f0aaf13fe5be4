//! Writes the fixtures' formula weights (shared/fixtures/README.md) of the
//! released MV-TAP configuration as a safetensors file, with the
//! configuration in its metadata: the weights `mvtap bench` times, as a
//! file that `mvtap track --weights` and `mvtap.Tracker(path)` open.
//!
//!     cargo run --release --example formula_weights -- w.safetensors

use std::collections::HashMap;

use mvtap::config::ModelConfig;
use mvtap::io::safetensors::{write_file, DType};
use mvtap::weights::formula::formula_store;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let Some(path) = std::env::args().nth(1) else {
        return Err("usage: formula_weights OUT.safetensors".into());
    };
    let cfg = ModelConfig::mvtap_released();
    let store = formula_store(&cfg)?;
    let tensors: Vec<_> = store
        .names()
        .map(|name| {
            let t = store.get(name).expect("listed by the store");
            (
                name,
                DType::F32,
                t.shape().to_vec(),
                bytemuck::cast_slice(t.data()),
            )
        })
        .collect();
    let metadata = HashMap::from([("config".to_string(), serde_json::to_string(&cfg)?)]);
    write_file(std::path::Path::new(&path), &tensors, metadata)?;
    eprintln!(
        "{path}: {} tensors, the released MV-TAP configuration",
        tensors.len()
    );
    Ok(())
}
