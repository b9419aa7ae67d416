//! The RoPE-position cache the reference keeps in each Point (`pos_0` … `pos_3`), as an
//! explicit value.

use alloc::collections::BTreeMap;
use alloc::collections::btree_map::Entry;
use alloc::vec::Vec;

/// The positions of one level and serialization row, one per padded slot:
/// `grid[order[pad]]` (integers) or `coord[order[pad]]` (floats).
#[derive(Clone, Debug, PartialEq)]
pub enum Positions {
    /// Integer grid coordinates: what the PTv3 encoder and upsampler blocks store.
    Grid(Vec<[i32; 3]>),
    /// Float coordinates: what the fusion encoder's point self-attention stores.
    Coord(Vec<[f32; 3]>),
}

/// The cache `(level, row) → positions`, **first writer wins** (spec §3.4.3, §4.4).
///
/// The reference's `get_pos` stores under `pos_{row}` of the level's Point on first use and
/// returns the stored value afterwards, whoever stored it. The encoder's blocks fill it with
/// integer grid coordinates for every row they use; a later module (the fusion encoder) must
/// call [`PositionCache::get_or_insert_with`] with its float coordinates and use what it
/// gets back — in the LARGE model the encoder has already filled every row of level 2, so
/// the fusion rotates by grid coordinates.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PositionCache {
    entries: BTreeMap<(usize, usize), Positions>,
}

impl PositionCache {
    /// An empty cache.
    pub fn new() -> Self {
        Self::default()
    }

    /// Bytes of the stored positions.
    pub fn heap_bytes(&self) -> usize {
        self.entries
            .values()
            .map(|p| match p {
                Positions::Grid(g) => size_of_val(&**g),
                Positions::Coord(c) => size_of_val(&**c),
            })
            .sum()
    }

    /// The positions of `(level, row)`, if stored.
    pub fn get(&self, level: usize, row: usize) -> Option<&Positions> {
        self.entries.get(&(level, row))
    }

    /// The stored positions of `(level, row)`, or `make()`'s, stored first.
    pub fn get_or_insert_with(
        &mut self,
        level: usize,
        row: usize,
        make: impl FnOnce() -> Positions,
    ) -> &Positions {
        self.entries.entry((level, row)).or_insert_with(make)
    }

    /// Like [`PositionCache::get_or_insert_with`] for a `make` that can fail (nothing is
    /// stored then).
    ///
    /// # Errors
    /// `make`'s error.
    pub fn try_get_or_insert_with<E>(
        &mut self,
        level: usize,
        row: usize,
        make: impl FnOnce() -> Result<Positions, E>,
    ) -> Result<&Positions, E> {
        match self.entries.entry((level, row)) {
            Entry::Occupied(e) => Ok(e.into_mut()),
            Entry::Vacant(e) => Ok(e.insert(make()?)),
        }
    }

    /// Every entry, by `(level, row)`.
    pub fn iter(&self) -> impl Iterator<Item = (&(usize, usize), &Positions)> {
        self.entries.iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    #[test]
    fn first_writer_wins() {
        let mut c = PositionCache::new();
        let first = c
            .get_or_insert_with(2, 0, || Positions::Grid(vec![[1, 2, 3]]))
            .clone();
        let again = c.get_or_insert_with(2, 0, || Positions::Coord(vec![[0.5; 3]]));
        assert_eq!(*again, first);
        assert!(c.get(2, 1).is_none());
        assert!(c.try_get_or_insert_with(2, 1, || Err(())).is_err());
        assert!(c.get(2, 1).is_none());
        assert_eq!(c.try_get_or_insert_with(2, 0, || Err(())), Ok(&first));
        assert_eq!(c.iter().count(), 1);
    }
}
