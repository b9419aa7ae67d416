//! The one NPY parser on arbitrary bytes: `parse_npy` (header, dtype, shape arithmetic)
//! with every value read back, and the point-cloud reader on top of it, `read_npy`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(array) = unicorrn_model::parse_npy(data) {
        let count = array
            .shape
            .iter()
            .try_fold(1usize, |n, &d| n.checked_mul(d));
        let values = array.values_f64();
        assert_eq!(
            Some(values.len()),
            count,
            "values of shape {:?}",
            array.shape
        );
    }
    if let Ok(points) = unicorrn_model::read_npy(data) {
        let _ = points.len();
    }
});
