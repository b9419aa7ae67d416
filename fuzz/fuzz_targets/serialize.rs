//! Serialization of arbitrary coordinates and batch offsets: never a panic, and whenever it
//! succeeds the result is internally consistent (orders sort the codes, inverses invert them,
//! pooling keeps every point in exactly one cluster).
#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use unicorrn_serialize::{CURVES, Curve, serialize};

#[derive(Arbitrary, Debug)]
struct Input {
    grid: Vec<[i32; 3]>,
    offsets: Vec<usize>,
    curves: Vec<u8>,
    row_perm: Vec<usize>,
}

fuzz_target!(|input: Input| {
    let curves: Vec<Curve> = input.curves.iter().take(8).map(|c| CURVES[usize::from(*c) % 4]).collect();
    let Ok(mut s) = serialize(&input.grid, &input.offsets, &curves) else { return };
    for row in s.rows() {
        let (code, order, inverse) = (row.code(), row.order(), row.inverse());
        assert!(order.windows(2).all(|w| code[w[0]] <= code[w[1]]), "order does not sort the codes");
        assert!(order.iter().enumerate().all(|(j, &p)| inverse[p] == j), "inverse does not invert order");
    }
    let _ = s.permute_rows(&input.row_perm);
    let pooled = s.pool();
    assert_eq!(pooled.cluster().len(), input.grid.len());
    assert!(pooled.cluster().iter().all(|&c| c < pooled.clusters()));
});
