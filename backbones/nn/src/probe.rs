//! Named intermediates of a forward pass, for parity tests and debugging.

use unicorrn_tensor::MatRef;

/// Receives intermediate tensors by the fixture's name for them (`"enc.block0"`, …).
pub trait Probe {
    /// Whether anything is recorded at all (lets a module skip preparing a tensor).
    fn enabled(&self) -> bool {
        true
    }
    /// Called once per intermediate, in forward order.
    fn record(&mut self, name: &str, tensor: MatRef<'_>);
}

/// Records nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoProbe;

impl Probe for NoProbe {
    fn enabled(&self) -> bool {
        false
    }

    fn record(&mut self, _name: &str, _tensor: MatRef<'_>) {}
}
