//! PTv3 serialization of your own point cloud: voxelise it, order it along the z-order
//! (Morton) and Hilbert curves, and pool it to the next, twice coarser level.
//!
//! Run with `cargo run -p unicorrn-serialize --example orders`.

use unicorrn_serialize::{CURVES, Curve, SerializeError, serialize};

fn main() -> Result<(), SerializeError> {
    // Your cloud in metres, and the voxel size (the model's is 2 cm on unit-sphere scans).
    let cloud: [[f32; 3]; 8] = [
        [0.010, 0.020, 0.000],
        [0.090, 0.010, 0.030],
        [0.050, 0.070, 0.010],
        [0.012, 0.028, 0.004], // same voxel as point 0
        [0.150, 0.150, 0.150],
        [0.030, 0.110, 0.070],
        [0.130, 0.050, 0.090],
        [0.070, 0.030, 0.130],
    ];
    let voxel = 0.02f32;
    // Grid coordinates are voxel indices counted from the cloud's minimum (PTv3's grid_coord).
    let min = (0..3).map(|a| cloud.iter().map(|p| p[a]).fold(f32::INFINITY, f32::min));
    let min: Vec<f32> = min.collect();
    let grid: Vec<[i32; 3]> = cloud
        .iter()
        .map(|p| [0, 1, 2].map(|a| ((p[a] - min[a]) / voxel).floor() as i32))
        .collect();
    println!("grid coordinates: {grid:?}");

    // One cloud in the batch: offsets are cumulative end indices.
    let s = serialize(&grid, &[grid.len()], &CURVES)?;
    println!("depth (bits per axis) = {}", s.depth());
    for row in s.rows() {
        println!(
            "{:>13}: order {:?}, codes {:?}",
            row.curve().name(),
            row.order(),
            row.code()
        );
        // `inverse` undoes `order`.
        assert!(
            row.order()
                .iter()
                .enumerate()
                .all(|(k, &i)| row.inverse()[i] == k)
        );
    }

    // The Hilbert curve never jumps: on a full 4 × 4 × 4 grid, consecutive voxels of the
    // order are face neighbours. The z-order jumps.
    let full: Vec<[i32; 3]> = (0..64).map(|i| [i % 4, (i / 4) % 4, i / 16]).collect();
    let s_full = serialize(&full, &[64], &[Curve::Z, Curve::Hilbert])?;
    for row in s_full.rows() {
        let steps = row.order().windows(2).filter(|w| {
            let (a, b) = (full[w[0]], full[w[1]]);
            (0..3).map(|k| (a[k] - b[k]).abs()).sum::<i32>() == 1
        });
        println!(
            "{:>13}: {} of 63 steps on the full 4³ grid go to a face neighbour",
            row.curve().name(),
            steps.count()
        );
    }

    // Stride-2 pooling: points sharing (batch, grid >> 1) form one coarse point.
    let pooling = s.pool();
    println!(
        "pooling: {} points → {} clusters",
        s.len(),
        pooling.clusters()
    );
    for c in 0..pooling.clusters() {
        println!(
            "  cluster {c}: points {:?}",
            pooling.members(c).expect("c < clusters")
        );
    }
    println!("coarse grid: {:?}", pooling.coarse_grid(&grid)?);
    println!("coarse depth = {}", pooling.coarse().depth());
    Ok(())
}
