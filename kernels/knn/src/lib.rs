//! UniCorrn kernel (work in progress).
#![no_std]
#![forbid(unsafe_code)]
