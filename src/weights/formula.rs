//! The deterministic "formula" weights of the golden fixtures: every
//! parameter regenerated from its state-dict name (see fixtures/README.md).
//! Used by the tests and benchmarks to run configurations whose weights are
//! not shipped.

/// 64-bit FNV-1a of the UTF-8 bytes of `name`.
pub(crate) fn fnv1a64(name: &str) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in name.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

/// The `n` uniform values u_1..u_n in [-1, 1) of the tensor `name`.
pub(crate) fn uniform(name: &str, n: usize) -> Vec<f32> {
    let seed = fnv1a64(name);
    (1..=n as u64)
        .map(|i| {
            let mut z = seed.wrapping_add(i.wrapping_mul(0x9E3779B97F4A7C15));
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
            z ^= z >> 31;
            ((z >> 40) as f32 - 8_388_608.0) / 8_388_608.0
        })
        .collect()
}

/// The parameter `name` of `shape` as the fixtures define it.
pub(crate) fn parameter(name: &str, shape: &[usize]) -> Vec<f32> {
    let n: usize = shape.iter().product();
    let u = uniform(name, n);
    if name.ends_with("virual_tracks") {
        u
    } else if name.ends_with(".bias") {
        u.into_iter().map(|x| 0.1 * x).collect()
    } else if shape.len() >= 2 {
        let fan_in: usize = shape[1..].iter().product();
        let s = 1.0 / (fan_in as f32).sqrt();
        u.into_iter().map(|x| x * s).collect()
    } else {
        u.into_iter().map(|x| 1.0 + 0.1 * x).collect()
    }
}

/// The standard 1-D sin-cos table (`window_len` rows of `dim` values),
/// computed in f64 and rounded to f32: row p holds sin(p * w_i) for the first
/// half and cos(p * w_i) for the second, w_i = 10000^(-i / (dim / 2)).
pub(crate) fn sincos_table(dim: usize, window_len: usize) -> Vec<f32> {
    let half = dim / 2;
    let mut out = vec![0f32; window_len * dim];
    for p in 0..window_len {
        for i in 0..half {
            let omega = 1.0 / 10000f64.powf(i as f64 / (dim as f64 / 2.0));
            let a = p as f64 * omega;
            out[p * dim + i] = a.sin() as f32;
            out[p * dim + half + i] = a.cos() as f32;
        }
    }
    out
}

/// A full weight store for `cfg` with every parameter from the formula and
/// `time_emb` the sin-cos table, as the fixtures' "formula" cases.
pub fn formula_store(cfg: &crate::config::ModelConfig) -> crate::error::Result<super::WeightStore> {
    let mut store = super::WeightStore::new();
    for (name, shape) in crate::config::params::parameter_shapes(cfg) {
        let data = parameter(&name, &shape);
        store.insert(name, super::Tensor::from_vec(shape, data)?);
    }
    let d = cfg.input_dim();
    store.insert(
        "time_emb",
        super::Tensor::from_vec(vec![1, cfg.window_len, d], sincos_table(d, cfg.window_len))?,
    );
    store.set_config(cfg.clone());
    Ok(store)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_readme_check_values() {
        assert_eq!(fnv1a64("fnet.conv1.weight"), 0x3c6608851a7d5acf);
        let u = uniform("fnet.conv1.weight", 3);
        assert_eq!(u, vec![0.3714434, -0.32620394, -0.9092879]);
    }
}
