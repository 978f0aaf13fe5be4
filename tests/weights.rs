//! Weight files: typed errors for bad files, dtype conversion, inference of
//! the configuration from shapes.

mod common;

use common::*;
use mvtap::config::ModelConfig;
use mvtap::weights::{formula::formula_store, load_safetensors_bytes, Tensor, WeightStore};
use mvtap::{Error, Tracker};
use safetensors::tensor::{Dtype, TensorView};

fn tiny_bytes() -> Vec<u8> {
    std::fs::read(fixture_dir("mvtap_tiny").join("weights.safetensors")).unwrap()
}

#[test]
fn truncated_files_and_absurd_headers_are_format_errors() {
    let bytes = tiny_bytes();
    for cut in [0, 7, 8, 100, bytes.len() / 2, bytes.len() - 1] {
        let r = load_safetensors_bytes(&bytes[..cut]);
        assert!(matches!(r, Err(Error::WeightFormat(_))), "cut at {cut}");
    }
    let mut absurd = bytes.clone();
    absurd[..8].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
    assert!(matches!(
        load_safetensors_bytes(&absurd),
        Err(Error::WeightFormat(_))
    ));
    let mut garbage = bytes.clone();
    garbage[8] = b'#';
    assert!(matches!(
        load_safetensors_bytes(&garbage),
        Err(Error::WeightFormat(_))
    ));
}

#[test]
fn missing_and_misshapen_tensors_name_themselves() {
    let case = load_case("mvtap_tiny");
    let mut store = WeightStore::new();
    for name in case.weights.names().filter(|n| *n != "corr_mlp.fc2.bias") {
        store.insert(name, case.weights.get(name).unwrap().clone());
    }
    match Tracker::with_config(&store, &case.config) {
        Err(Error::MissingTensor { name }) => assert_eq!(name, "corr_mlp.fc2.bias"),
        other => panic!("expected a missing tensor, got {:?}", other.err()),
    }
    store.insert(
        "corr_mlp.fc2.bias",
        Tensor::from_vec(vec![255], vec![0.0; 255]).unwrap(),
    );
    match Tracker::with_config(&store, &case.config) {
        Err(Error::TensorShape {
            name,
            expected,
            found,
        }) => {
            assert_eq!(name, "corr_mlp.fc2.bias");
            assert_eq!(expected, vec![256]);
            assert_eq!(found, vec![255]);
        }
        other => panic!("expected a shape error, got {:?}", other.err()),
    }
}

#[test]
fn integer_tensors_are_dtype_errors_and_halves_convert() {
    let ints = [1u8, 0, 0, 0, 0, 0, 0, 0];
    let view = TensorView::new(Dtype::I64, vec![1], &ints).unwrap();
    let bytes = safetensors::serialize([("step", view)], None).unwrap();
    match load_safetensors_bytes(&bytes) {
        Err(Error::TensorDtype { name, dtype }) => {
            assert_eq!(name, "step");
            assert!(dtype.contains("I64"));
        }
        other => panic!("expected a dtype error, got {:?}", other.err()),
    }

    let vals = [0.5f32, -1.25, 3.0, 1e-3];
    let f16: Vec<u8> = vals
        .iter()
        .flat_map(|v| half::f16::from_f32(*v).to_le_bytes())
        .collect();
    let bf16: Vec<u8> = vals
        .iter()
        .flat_map(|v| half::bf16::from_f32(*v).to_le_bytes())
        .collect();
    let bytes = safetensors::serialize(
        [
            ("a", TensorView::new(Dtype::F16, vec![2, 2], &f16).unwrap()),
            ("b", TensorView::new(Dtype::BF16, vec![4], &bf16).unwrap()),
        ],
        None,
    )
    .unwrap();
    let store = load_safetensors_bytes(&bytes).unwrap();
    assert_eq!(store.get("a").unwrap().shape(), &[2, 2]);
    assert_close_abs("f16", store.get("a").unwrap().data(), &vals, 1e-3);
    assert_close_abs("bf16", store.get("b").unwrap().data(), &vals, 2e-2);
}

#[test]
fn bad_config_metadata_is_an_error() {
    let view = TensorView::new(Dtype::F32, vec![1], &[0u8; 4]).unwrap();
    let meta = [("config".to_string(), "{\"family\": \"mvtap\"}".to_string())]
        .into_iter()
        .collect();
    let bytes = safetensors::serialize([("x", view)], Some(meta)).unwrap();
    assert!(matches!(
        load_safetensors_bytes(&bytes),
        Err(Error::WeightFormat(_))
    ));
}

#[test]
fn configuration_is_inferred_from_shapes() {
    for cfg in [
        ModelConfig::mvtap_released(),
        ModelConfig::cotracker3_offline_released(),
    ] {
        let store = formula_store(&cfg).unwrap();
        let shapes: Vec<(&str, &[usize])> = store
            .names()
            .map(|n| (n, store.get(n).unwrap().shape()))
            .collect();
        assert_eq!(ModelConfig::infer(&shapes, None).unwrap(), cfg);
    }
    // The tiny case: everything but the resolution (not in any shape).
    let case = load_case("mvtap_tiny");
    let shapes: Vec<(&str, &[usize])> = case
        .weights
        .names()
        .map(|n| (n, case.weights.get(n).unwrap().shape()))
        .collect();
    let inferred = ModelConfig::infer(&shapes, None).unwrap();
    assert_eq!(
        inferred,
        ModelConfig {
            model_resolution: [384, 512],
            ..case.config.clone()
        }
    );
}
