//! The data layer of aigen: annotation records (R2R, REVERIE), Matterport3D-style navigation
//! graphs, per-step trajectory views, object sources, feature stores and the synthetic demo world.
//!
//! Nothing here touches tensors, so the crate builds in seconds and can be used on its own.

pub mod annotations;
pub mod demo;
pub mod detections;
pub mod digest;
pub mod error;
pub mod export;
pub mod features;
pub mod graph;
pub mod ids;
pub mod json;
pub mod layout;
pub mod objects;
pub mod prompt;
pub mod provenance;
pub mod sample;
pub mod selection;
pub mod shard;
pub mod stats;
pub mod trainlog;
pub mod trajectory;
pub mod validate;

pub use error::{DataError, Result};

pub use annotations::{Dataset, Episode, Grouping};
pub use graph::{GraphSet, NavGraph};
pub use ids::{InstrId, ScanId, ViewpointId};
pub use layout::DataRoot;
