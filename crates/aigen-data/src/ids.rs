//! Id newtypes, so that a scan id can never be passed where a viewpoint id is expected.

use serde::{Deserialize, Serialize};
use std::fmt;

macro_rules! string_id {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
        #[serde(transparent)]
        pub struct $name(pub String);

        impl $name {
            pub fn as_str(&self) -> &str {
                &self.0
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&self.0)
            }
        }

        impl From<&str> for $name {
            fn from(s: &str) -> Self {
                Self(s.to_owned())
            }
        }

        impl From<String> for $name {
            fn from(s: String) -> Self {
                Self(s)
            }
        }
    };
}

string_id!(
    /// A Matterport3D (or HM3D) building id such as `17DRP5sb8fy`.
    ScanId
);
string_id!(
    /// A viewpoint id: the `image_id` of a connectivity record (32 hex chars on Matterport3D).
    ViewpointId
);
string_id!(
    /// An instruction id as DUET builds it: `<path_id>_<k>` (R2R) or `<path_id>_<objId>_<k>` (REVERIE).
    InstrId
);

/// The key of one `<scan>_<viewpoint>` entry in BBoxes, HDF5 feature files and detection files.
pub fn scan_viewpoint_key(scan: &ScanId, viewpoint: &ViewpointId) -> String {
    format!("{}_{}", scan.0, viewpoint.0)
}
