//! Batches as PTv3 describes them: `offset[b]` is the cumulative end index of cloud `b`, so
//! cloud `b` holds points `offset[b-1]..offset[b]` (with `offset[-1] = 0`).

use alloc::vec::Vec;
use core::ops::Range;

use crate::error::{OffsetsError, SerializeError};

/// Checks that `offsets` describes `points` points: at least one cloud, non-decreasing,
/// last offset equal to `points`. Empty clouds are allowed, as in the official
/// `offset2batch` (they simply own no points and no batch id appears for them).
///
/// # Errors
/// [`SerializeError::NoClouds`], or [`SerializeError::Offsets`] for offsets that go down or
/// do not end at `points`.
pub fn check_offsets(offsets: &[usize], points: usize) -> Result<(), SerializeError> {
    let Some(&last) = offsets.last() else {
        return Err(SerializeError::NoClouds);
    };
    let mut previous = 0;
    for (cloud, &offset) in offsets.iter().enumerate() {
        if offset < previous {
            return Err(OffsetsError::Decreasing {
                cloud,
                offset,
                previous,
            }
            .into());
        }
        previous = offset;
    }
    if last != points {
        return Err(OffsetsError::Total { last, points }.into());
    }
    Ok(())
}

/// The cloud (batch) id of every point, the official `offset2batch`.
///
/// # Errors
/// As [`check_offsets`].
pub fn batch_ids(offsets: &[usize], points: usize) -> Result<Vec<usize>, SerializeError> {
    check_offsets(offsets, points)?;
    let mut batch = Vec::with_capacity(points);
    for (b, range) in clouds(offsets) {
        batch.extend(range.map(|_| b));
    }
    Ok(batch)
}

/// `(batch id, point range)` of every cloud; `offsets` must be checked.
pub(crate) fn clouds(offsets: &[usize]) -> impl Iterator<Item = (usize, Range<usize>)> + '_ {
    offsets
        .iter()
        .scan(0, |start, &end| {
            let range = *start..end;
            *start = end;
            Some(range)
        })
        .enumerate()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_clouds_are_allowed() {
        assert_eq!(batch_ids(&[2, 2, 3], 3), Ok(alloc::vec![0, 0, 2]));
        assert_eq!(batch_ids(&[0, 0, 0], 0), Ok(alloc::vec![]));
    }

    #[test]
    fn bad_offsets_are_named() {
        assert_eq!(batch_ids(&[], 0), Err(SerializeError::NoClouds));
        assert_eq!(
            batch_ids(&[3, 2, 4], 4),
            Err(SerializeError::Offsets(OffsetsError::Decreasing {
                cloud: 1,
                offset: 2,
                previous: 3
            }))
        );
        assert_eq!(
            batch_ids(&[1, 3], 4),
            Err(SerializeError::Offsets(OffsetsError::Total {
                last: 3,
                points: 4
            }))
        );
    }
}
