//! The restricted unpickler on arbitrary bytes: errors, never panics, and
//! stays within its limits.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mvtap::io::pickle::{unpickle, Limits};

fuzz_target!(|data: &[u8]| {
    let limits = Limits {
        max_items: 1 << 16,
        max_objects: 1 << 16,
        ..Limits::default()
    };
    if let Ok(u) = unpickle(data, &limits) {
        assert!(u.object_count() <= limits.max_objects);
        let _ = u.dict_get(u.root(), "state_dict");
    }
});
