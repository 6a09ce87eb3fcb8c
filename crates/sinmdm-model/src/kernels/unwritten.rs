//! A buffer that a kernel fills completely before anyone reads it, handed out without the
//! zeroing pass that `vec![0.0; n]` (or `flex_buf::zeros`) makes first.
//!
//! Why: the Winograd transforms and GroupNorm write every element of their outputs, and at the
//! paper's training shape a zeroing pass over those buffers (25 MB for one transformed input) was
//! about 4 % of a step's CPU samples: one more full write of memory that is then written again.
//! The slots are `MaybeUninit`, so nothing can read them before they are written; the one unsafe
//! step is [`Unwritten::assume_written`], whose callers state why every slot was written.
//! In this crate's tests (and debug builds) the slots start as NaN, so a slot that a kernel
//! missed fails any test that checks its output (the comparisons reject non-finite values),
//! instead of reading arbitrary memory.

#![allow(unsafe_code)]

use std::mem::MaybeUninit;

/// Room for `len` floats, none written yet.
pub(crate) struct Unwritten {
    buf: Vec<f32>,
    len: usize,
}

impl Unwritten {
    /// Room for `len` floats.
    pub(crate) fn new(len: usize) -> Self {
        let mut buf = Vec::with_capacity(len);
        if cfg!(any(test, debug_assertions)) {
            for slot in &mut buf.spare_capacity_mut()[..len] {
                slot.write(f32::NAN);
            }
        }
        Self { buf, len }
    }

    /// The slots, to be written.
    pub(crate) fn slots(&mut self) -> &mut [MaybeUninit<f32>] {
        &mut self.buf.spare_capacity_mut()[..self.len]
    }

    /// The written buffer.
    ///
    /// # Safety
    /// Every one of the `len` slots must have been written.
    pub(crate) unsafe fn assume_written(mut self) -> Vec<f32> {
        // SAFETY: the caller guarantees that all `len` slots, which lie inside the capacity,
        // hold written values.
        unsafe { self.buf.set_len(self.len) };
        self.buf
    }
}

/// `slots` as the floats they hold, for a kernel that wrote them and now reads them back.
///
/// # Safety
/// Every slot must have been written.
pub(crate) unsafe fn assume_written_mut(slots: &mut [MaybeUninit<f32>]) -> &mut [f32] {
    // SAFETY: `MaybeUninit<f32>` has the layout of `f32`, and the caller guarantees that every
    // slot holds a written value.
    unsafe { &mut *(slots as *mut [MaybeUninit<f32>] as *mut [f32]) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_slots_come_back_in_order() {
        let mut u = Unwritten::new(5);
        for (i, slot) in u.slots().iter_mut().enumerate() {
            slot.write(i as f32 * 1.5);
        }
        // SAFETY: the loop wrote all five slots.
        let v = unsafe { u.assume_written() };
        assert_eq!(v, [0.0, 1.5, 3.0, 4.5, 6.0]);
        let mut empty = Unwritten::new(0);
        assert!(empty.slots().is_empty());
        // SAFETY: there is no slot to write.
        assert!(unsafe { empty.assume_written() }.is_empty());
    }
}
