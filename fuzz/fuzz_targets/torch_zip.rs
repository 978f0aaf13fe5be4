//! A whole `torch.save` archive on arbitrary bytes: zip structure, CRCs,
//! pickle, storages, strides, conversion to a weight store.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mvtap::checkpoint::{ConfigOverrides, Limits, TorchCheckpoint};

fuzz_target!(|data: &[u8]| {
    let limits = Limits {
        max_entry_bytes: 1 << 24,
        max_gather_bytes: 1 << 24,
        ..Limits::default()
    };
    if let Ok(ckpt) = TorchCheckpoint::from_bytes(data, &limits) {
        for t in ckpt.tensors() {
            let n: usize = t.shape.iter().product();
            assert_eq!(ckpt.bytes(t).len(), n * t.elem.size());
        }
        let _ = ckpt.to_weight_store(&ConfigOverrides::default());
    }
});
