//! The one integration-test binary of the workspace (one binary keeps link time down).

mod architecture;
mod load;
mod parity_vit;
