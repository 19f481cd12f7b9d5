//! i2s-sweep studies, shared by the coordinator and the workers:
//!
//! - [`spec`]: reading, validating and preparing a study file (identity hash,
//!   inputs) and its enumeration into jobs; [`schema`]: the typed study spec;
//!   [`sample`]: the sample spaces (grid axes, Monte Carlo draws, job seeds) the kinds
//!   share;
//! - [`settings`]: the `[pipeline]` table and its mapping onto the numeric stages'
//!   settings;
//! - [`job`]: a job as a kind's run sees it, its output, the job states and an exported
//!   row;
//! - [`context`]: the per-trial context the jobs of a study share, cached per input;
//! - [`check`]: the `check-trial` command;
//! - [`metrics`]: metric names and the metric groups every kind writes;
//! - [`kinds`]: the study kinds, one file each, and their registry;
//! - [`report`] and [`plots`]: the table and SVG helpers the kinds draw with;
//!   [`findings`]: the thesis' systematic findings tested with bootstrap intervals.
//!
//! Adding a study kind is one new file in `kinds/` plus one line in [`kinds::REGISTRY`].

pub mod check;
pub mod check_tracking;
pub mod context;
pub mod error;
pub mod findings;
pub mod i2s;
pub mod job;
pub mod kinds;
pub mod metrics;
pub mod plots;
pub mod report;
pub mod sample;
pub mod schema;
pub mod settings;
pub mod spec;

pub use error::{Error, Result};
pub use i2s_biomech as biomech;
