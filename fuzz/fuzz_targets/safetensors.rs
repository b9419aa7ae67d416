//! Safetensors checkpoints on arbitrary bytes: `SafetensorsFile::from_bytes` (the same
//! parser `open` runs on a memory map), then every tensor's raw view and its f32 load.
//! Never a panic, never an absurd allocation.
#![no_main]

use libfuzzer_sys::fuzz_target;
use unicorrn_model::SafetensorsFile;
use unicorrn_nn::WeightSource;

fuzz_target!(|data: &[u8]| {
    let Ok(file) = SafetensorsFile::from_bytes(data.to_vec()) else {
        return;
    };
    let _ = file.metadata();
    let keys = file.keys();
    assert_eq!(keys.len(), file.len());
    for key in keys {
        if let Some(raw) = file.raw(&key) {
            let _ = (raw.dtype, raw.shape, raw.bytes.len());
        }
        let _ = file.load(&key);
    }
});
