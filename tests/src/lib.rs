//! Support code for the workspace's integration tests.
#![forbid(unsafe_code)]
