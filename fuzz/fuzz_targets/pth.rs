//! The official `.pth` checkpoint reader (zip + pickle subset) on arbitrary bytes:
//! `PthCheckpoint::from_bytes`, then every tensor loaded as a weight source. Never a panic,
//! never an absurd allocation.
#![no_main]

use libfuzzer_sys::fuzz_target;
use unicorrn_model::PthCheckpoint;
use unicorrn_nn::WeightSource;

fuzz_target!(|data: &[u8]| {
    let Ok(checkpoint) = PthCheckpoint::from_bytes(data.to_vec()) else {
        return;
    };
    let _ = (checkpoint.dropped(), checkpoint.stripped_module_prefix());
    let keys = checkpoint.keys();
    assert_eq!(keys.len(), checkpoint.len());
    for key in keys {
        let _ = checkpoint.load(&key);
    }
});
