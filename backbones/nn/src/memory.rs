//! Tensors held in memory: tests, converted checkpoints, and random weights with the LARGE
//! shapes for benchmarking without a download.

use alloc::collections::BTreeMap;
use alloc::string::String;
use alloc::vec::Vec;

use crate::{LoadKind, Loaded, Param, SourceError, WeightSource};

/// A checkpoint in memory: key → f32 tensor.
#[derive(Clone, Debug, Default)]
pub struct MemoryWeights {
    tensors: BTreeMap<String, Param>,
}

impl MemoryWeights {
    /// An empty checkpoint.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds (or replaces) a tensor.
    pub fn insert(&mut self, key: impl Into<String>, param: Param) {
        self.tensors.insert(key.into(), param);
    }

    /// Removes a tensor, returning it.
    pub fn remove(&mut self, key: &str) -> Option<Param> {
        self.tensors.remove(key)
    }

    /// The tensor stored under `key`.
    pub fn get(&self, key: &str) -> Option<&Param> {
        self.tensors.get(key)
    }

    /// Number of tensors.
    pub fn len(&self) -> usize {
        self.tensors.len()
    }

    /// Whether there is no tensor.
    pub fn is_empty(&self) -> bool {
        self.tensors.is_empty()
    }

    /// Random weights with the given keys and shapes, reproducible from `seed`.
    ///
    /// Values are uniform in `±1/√fan_in` (fan_in = product of all but the first dimension),
    /// like PyTorch's default Linear initialisation, so activations keep a realistic scale
    /// through deep stacks; keys ending in `norm…weight` (LayerNorm scales) are 1, biases
    /// small. Meant for benchmarks at the LARGE size, not for accuracy. [`RandomWeights`]
    /// makes the same tensors one at a time, on demand.
    pub fn random(shapes: &[(String, Vec<usize>)], seed: u64) -> Self {
        let mut rng = SplitMix64(seed);
        let mut tensors = BTreeMap::new();
        for (key, shape) in shapes {
            let n: usize = shape.iter().product();
            let fan_in: usize = shape.iter().skip(1).product::<usize>().max(1);
            let bound = 1.0 / unicorrn_tensor::math::sqrt(fan_in as f32);
            let is_norm_scale = key.ends_with(".weight") && shape.len() == 1;
            let data: Vec<f32> = (0..n)
                .map(|_| {
                    if is_norm_scale {
                        1.0
                    } else {
                        bound * (2.0 * rng.next_f32() - 1.0)
                    }
                })
                .collect();
            if let Ok(p) = Param::owned(shape.clone(), data) {
                tensors.insert(key.clone(), p);
            }
        }
        Self { tensors }
    }
}

/// The weights of [`MemoryWeights::random`], made on demand: each tensor is generated when
/// the loader asks for it, so only what the model keeps is ever in memory (a bf16 load of
/// the LARGE model never holds its 2.4 GB of f32 weights). The same `shapes` and `seed`
/// give the same values as `MemoryWeights::random`, bit for bit.
#[derive(Clone, Debug)]
pub struct RandomWeights {
    /// Key → (shape, random draws consumed before it).
    tensors: BTreeMap<String, (Vec<usize>, u64)>,
    seed: u64,
}

impl RandomWeights {
    /// Random weights with the given keys and shapes, reproducible from `seed`.
    pub fn new(shapes: &[(String, Vec<usize>)], seed: u64) -> Self {
        let mut draws = 0u64;
        let mut tensors = BTreeMap::new();
        for (key, shape) in shapes {
            tensors.insert(key.clone(), (shape.clone(), draws));
            if !is_norm_scale(key, shape) {
                let n: usize = shape.iter().product();
                draws = draws.wrapping_add(n as u64);
            }
        }
        Self { tensors, seed }
    }

    /// The tensor `key`, generated now; `None` for a key not in the shapes.
    pub fn tensor(&self, key: &str) -> Option<Param> {
        let (shape, draws) = self.tensors.get(key)?;
        let n: usize = shape.iter().product();
        let fan_in: usize = shape.iter().skip(1).product::<usize>().max(1);
        let bound = 1.0 / unicorrn_tensor::math::sqrt(fan_in as f32);
        let data: Vec<f32> = if is_norm_scale(key, shape) {
            alloc::vec![1.0; n]
        } else {
            // SplitMix64 is a counter: its state after `d` draws is `seed + d·γ`, so each
            // tensor starts where the sequential generation would be.
            let mut rng = SplitMix64(
                self.seed
                    .wrapping_add(draws.wrapping_mul(SplitMix64::GAMMA)),
            );
            (0..n)
                .map(|_| bound * (2.0 * rng.next_f32() - 1.0))
                .collect()
        };
        Param::owned(shape.clone(), data).ok()
    }
}

impl WeightSource for RandomWeights {
    fn keys(&self) -> Vec<String> {
        self.tensors.keys().cloned().collect()
    }

    fn load(&self, key: &str) -> Result<Loaded, SourceError> {
        let param = self.tensor(key).ok_or(SourceError::Missing)?;
        Ok(Loaded {
            param,
            kind: LoadKind::Copied,
        })
    }
}

/// LayerNorm scales (`….weight` of one dimension) are 1 and draw nothing.
fn is_norm_scale(key: &str, shape: &[usize]) -> bool {
    key.ends_with(".weight") && shape.len() == 1
}

impl WeightSource for MemoryWeights {
    fn keys(&self) -> Vec<String> {
        self.tensors.keys().cloned().collect()
    }

    fn load(&self, key: &str) -> Result<Loaded, SourceError> {
        let param = self.tensors.get(key).cloned().ok_or(SourceError::Missing)?;
        Ok(Loaded {
            param,
            kind: LoadKind::Borrowed,
        })
    }
}

/// Reads a list of state-dict shapes, one `<key> <shape>` a line: the shape as comma-separated
/// dimensions (`1024,3,16,16`), or `scalar` for a 0-dimensional tensor (shape `[]`). Lines
/// starting with `#` and blank lines are skipped, and so is a malformed line. The crates
/// ship their part of the LARGE state dict in this form, for [`MemoryWeights::random`] and
/// [`RandomWeights`].
pub fn parse_shapes(text: &str) -> Vec<(String, Vec<usize>)> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .filter_map(|l| {
            let (key, shape) = l.split_once(' ')?;
            let shape = shape.trim();
            let dims = if shape == "scalar" {
                Vec::new()
            } else {
                shape
                    .split(',')
                    .map(|d| d.trim().parse().ok())
                    .collect::<Option<Vec<usize>>>()?
            };
            Some((key.into(), dims))
        })
        .collect()
}

/// A tiny, fast, reproducible generator (SplitMix64) for random weights.
struct SplitMix64(u64);

impl SplitMix64 {
    const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(Self::GAMMA);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_lists_read_keys_dims_and_scalars() {
        let text = "# a comment\n\na.weight 4,3\nb.sigma scalar\nbroken 4,x\nc.bias  2 \n";
        let shapes = parse_shapes(text);
        let want: [(&str, &[usize]); 3] =
            [("a.weight", &[4, 3]), ("b.sigma", &[]), ("c.bias", &[2])];
        assert_eq!(shapes.len(), want.len());
        for ((key, dims), (k, d)) in shapes.iter().zip(want) {
            assert_eq!((key.as_str(), dims.as_slice()), (k, d));
        }
    }
}
