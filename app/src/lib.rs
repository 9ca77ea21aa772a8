//! Tandem, the desktop app: the window ([`gui`]) and the command line ([`cli`]), wiring the
//! simulation, the protocols, the renderer and the input devices together.
//!
//! - [`gui`]: the eframe window;
//! - [`cli`]: the subcommands (headless runs, recordings, datasets, benchmarks);
//! - [`render_feed`]: the renderer as the recorder's camera feed;
//! - [`signals`]: SIGTERM and SIGINT as requests to finish cleanly (the window, `record`).

pub mod cli;
pub mod gui;
pub mod render_feed;
pub mod signals;
