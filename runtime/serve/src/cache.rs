//! The server's feature cache: the encodings of tagged inputs (protocol version 2), kept
//! within a byte budget, the least recently used dropped first.
//!
//! An entry is found by the client's frame id and by what else decides an encoding (the
//! [`Recipe`]), and it answers only for the content hash it was made from: a frame id reused
//! for new content misses and replaces the entry.

use std::collections::HashMap;
use std::sync::Arc;

use unicorrn_model::Encoding;

/// What decides an input's encoding besides its content.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Recipe {
    /// An image, in either role: prepared for 2D-2D, or for 2D-3D (`beside_cloud`: the
    /// official 2D-3D resize antialiases).
    Image {
        /// The other side is a cloud.
        beside_cloud: bool,
    },
    /// A cloud: prepared for 2D-3D (`beside_image`) or 3D-3D, on the grid of `voxel_bits`
    /// (the f64 voxel size's bits), serialized with its side's `seed`.
    Cloud {
        /// The other side is an image.
        beside_image: bool,
        /// The side's serialization seed (the request's seed for a source, `seed + 1` for a
        /// target).
        seed: u64,
        /// `f64::to_bits` of the voxel size the cloud was gridded with.
        voxel_bits: u64,
    },
}

/// Where an encoding is kept: the client's frame id and the recipe.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct CacheKey {
    /// The client's frame id.
    pub frame_id: u64,
    /// What else made the encoding.
    pub recipe: Recipe,
}

#[derive(Debug)]
struct Entry {
    /// The content hash the encoding was made from.
    hash: u64,
    encoding: Arc<Encoding>,
    bytes: usize,
    /// The cache's clock at the last use.
    used_at: u64,
}

/// Encodings by [`CacheKey`], at most `budget` bytes of them ([`Encoding::bytes`]).
#[derive(Debug, Default)]
pub struct FeatureCache {
    budget: usize,
    used: usize,
    clock: u64,
    entries: HashMap<CacheKey, Entry>,
}

impl FeatureCache {
    /// An empty cache holding at most `budget` bytes (0: keeps nothing).
    pub fn new(budget: usize) -> Self {
        Self {
            budget,
            ..Self::default()
        }
    }

    /// The byte budget.
    pub fn budget(&self) -> usize {
        self.budget
    }

    /// Bytes held now.
    pub fn used(&self) -> usize {
        self.used
    }

    /// Encodings held now.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// `true` when it holds nothing.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The encoding kept under `key`, if it was made from content with `hash`; a use makes
    /// it the most recently used.
    pub fn get(&mut self, key: &CacheKey, hash: u64) -> Option<Arc<Encoding>> {
        self.clock += 1;
        let entry = self.entries.get_mut(key).filter(|e| e.hash == hash)?;
        entry.used_at = self.clock;
        Some(Arc::clone(&entry.encoding))
    }

    /// Keeps `encoding`, made from content with `hash`, under `key` (replacing what was
    /// there), dropping the least recently used entries until it fits. Returns `false`, and
    /// keeps nothing new, when it alone is larger than the budget.
    pub fn insert(&mut self, key: CacheKey, hash: u64, encoding: Arc<Encoding>) -> bool {
        let bytes = encoding.bytes();
        if let Some(old) = self.entries.remove(&key) {
            self.used -= old.bytes;
        }
        if bytes > self.budget {
            return false;
        }
        while self.used + bytes > self.budget {
            let Some(oldest) = self
                .entries
                .iter()
                .min_by_key(|(_, e)| e.used_at)
                .map(|(k, _)| *k)
            else {
                break;
            };
            if let Some(dropped) = self.entries.remove(&oldest) {
                self.used -= dropped.bytes;
            }
        }
        self.clock += 1;
        self.used += bytes;
        self.entries.insert(
            key,
            Entry {
                hash,
                encoding,
                bytes,
                used_at: self.clock,
            },
        );
        true
    }

    /// Whether an encoding is kept under `key` (for whatever content).
    pub fn contains(&self, key: &CacheKey) -> bool {
        self.entries.contains_key(key)
    }
}
