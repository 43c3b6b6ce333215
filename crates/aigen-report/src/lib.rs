//! `aigen report`: a self-contained static HTML site for a predictions file next to its split.
//!
//! VLN instructions are judged by reading them beside the path they describe. The site has an
//! index with the corpus metrics and a sortable, filterable table of items; one page per item
//! with a top-down map of the scan's navigation graph (the path's levels in full, the others
//! faded, the path with its direction, start and goal), the generated instruction beside the
//! human ones, the item's scores, the objects at the final viewpoint and, when the panorama
//! images are at hand, the frontal view of each step; and the training curves of a run.
//! Nothing is fetched from the network: pages, maps, styles and copied images live in the site.
//!
//! ```no_run
//! # fn main() -> aigen_report::Result<()> {
//! use aigen_report::{write_report, ReportConfig};
//! use aigen_metrics::evaluate::{Metric, Options};
//! let config = ReportConfig {
//!     split: "R2R_val_unseen.json".into(),
//!     predictions: "preds.json".into(),
//!     grouping: None,
//!     connectivity: "connectivity".into(),
//!     objects: None,
//!     images: None,
//!     run: None,
//!     evaluation: Options { metrics: vec![Metric::Bleu, Metric::CiderD], ..Options::default() },
//!     title: None,
//!     prompts: None,
//!     provenance: None,
//! };
//! let summary = write_report(&config, "site".as_ref())?;
//! println!("{} items -> {}", summary.items, summary.index.display());
//! # Ok(()) }
//! ```

pub mod check;
pub mod curves;
pub mod error;
pub mod html;
pub mod map;
pub mod site;

pub use error::{ReportError, Result};
pub use site::{check_report, write_report, ReportConfig, Summary, MARKER};
