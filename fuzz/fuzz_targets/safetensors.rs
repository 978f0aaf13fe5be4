//! The safetensors loader on arbitrary bytes (header size limits,
//! overlapping or out-of-range offsets, dtypes, `config` metadata).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(store) = mvtap::weights::load_safetensors_bytes(data) {
        for name in store.names() {
            if let Some(t) = store.get(name) {
                assert_eq!(t.data().len(), t.shape().iter().product::<usize>());
            }
        }
    }
});
