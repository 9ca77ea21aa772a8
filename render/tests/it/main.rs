//! The crate's integration tests, one module per file in one binary: every test binary
//! links the whole dependency tree, so one per crate keeps the test build short.

mod image_painter;
mod offscreen;
