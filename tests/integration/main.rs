//! The one integration-test binary of the workspace (one binary keeps link time down).
#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "integration tests read files and spawn cargo"
)]

mod architecture;
mod bf16_model;
mod configs;
mod encode;
mod fuzz_regressions;
mod hostile_readers;
mod load;
mod modelnet;
mod parity_fusion;
mod parity_matching;
mod parity_model;
mod parity_ptv3;
mod parity_vit;
mod preprocess;
mod pth;
mod workspace;
