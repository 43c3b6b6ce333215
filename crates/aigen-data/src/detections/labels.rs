//! Class names for detectors' integer class ids: ADE20K-150 built in, or a map from a file.

use crate::error::{DataError, Result};
use crate::json;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// ADE20K-150 in Mask2Former's panoptic class order, each name cut to its first synonym
/// ("chest of drawers, chest, bureau, dresser" is "chest of drawers").
const ADE20K_150: [&str; 150] = [
    "wall",
    "building",
    "sky",
    "floor",
    "tree",
    "ceiling",
    "road",
    "bed",
    "window",
    "grass",
    "cabinet",
    "sidewalk",
    "person",
    "earth",
    "door",
    "table",
    "mountain",
    "plant",
    "curtain",
    "chair",
    "car",
    "water",
    "painting",
    "sofa",
    "shelf",
    "house",
    "sea",
    "mirror",
    "rug",
    "field",
    "armchair",
    "seat",
    "fence",
    "desk",
    "rock",
    "wardrobe",
    "lamp",
    "tub",
    "rail",
    "cushion",
    "base",
    "box",
    "column",
    "signboard",
    "chest of drawers",
    "counter",
    "sand",
    "sink",
    "skyscraper",
    "fireplace",
    "refrigerator",
    "grandstand",
    "path",
    "stairs",
    "runway",
    "case",
    "pool table",
    "pillow",
    "screen door",
    "stairway",
    "river",
    "bridge",
    "bookcase",
    "blind",
    "coffee table",
    "toilet",
    "flower",
    "book",
    "hill",
    "bench",
    "countertop",
    "stove",
    "palm",
    "kitchen island",
    "computer",
    "swivel chair",
    "boat",
    "bar",
    "arcade machine",
    "hovel",
    "bus",
    "towel",
    "light",
    "truck",
    "tower",
    "chandelier",
    "awning",
    "street lamp",
    "booth",
    "tv",
    "plane",
    "dirt track",
    "clothes",
    "pole",
    "land",
    "bannister",
    "escalator",
    "ottoman",
    "bottle",
    "buffet",
    "poster",
    "stage",
    "van",
    "ship",
    "fountain",
    "conveyer belt",
    "canopy",
    "washer",
    "plaything",
    "pool",
    "stool",
    "barrel",
    "basket",
    "falls",
    "tent",
    "bag",
    "minibike",
    "cradle",
    "oven",
    "ball",
    "food",
    "step",
    "tank",
    "trade name",
    "microwave",
    "pot",
    "animal",
    "bicycle",
    "lake",
    "dishwasher",
    "screen",
    "blanket",
    "sculpture",
    "hood",
    "sconce",
    "vase",
    "traffic light",
    "tray",
    "trash can",
    "fan",
    "pier",
    "crt screen",
    "plate",
    "monitor",
    "bulletin board",
    "shower",
    "radiator",
    "glass",
    "clock",
    "flag",
];

/// A detector's class name as aigen uses it: trimmed, cut to its first synonym.
pub fn first_synonym(name: &str) -> &str {
    name.split(',').next().unwrap_or("").trim()
}

/// Integer class ids to names.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelMap {
    names: BTreeMap<u64, String>,
    /// Where the map came from, for messages: "ADE20K-150 (built in)" or the file.
    pub source: String,
}

impl Default for LabelMap {
    fn default() -> Self {
        Self::ade20k()
    }
}

impl LabelMap {
    /// ADE20K-150 as Mask2Former's ADE20K panoptic models number it (`label_id` 0..149).
    pub fn ade20k() -> Self {
        LabelMap {
            names: (0u64..)
                .zip(ADE20K_150.iter().map(|s| s.to_string()))
                .collect(),
            source: "ADE20K-150 (built in)".into(),
        }
    }

    /// A JSON list of names (index = id), an object `{"<id>": name}`, or a Hugging Face
    /// `config.json` holding `id2label`. Names are cut to their first synonym.
    pub fn from_file(path: &Path) -> Result<Self> {
        Self::from_value(path, &json::read_json(path)?)
    }

    /// [`Self::from_file`] on parsed JSON (`path` names it in errors).
    pub fn from_value(path: &Path, value: &Value) -> Result<Self> {
        let bad =
            |record: String, message: &str| DataError::field(path, record, "<label>", message);
        let entries: Vec<(String, &Value)> = match value {
            Value::Array(list) => list
                .iter()
                .enumerate()
                .map(|(i, v)| (i.to_string(), v))
                .collect(),
            Value::Object(map) => {
                let map = match map.get("id2label") {
                    Some(Value::Object(inner)) => inner,
                    Some(_) => return Err(bad("id2label".into(), "expected an object")),
                    None => map,
                };
                map.iter().map(|(k, v)| (k.clone(), v)).collect()
            }
            _ => {
                return Err(bad(
                    "<root>".into(),
                    "expected a list of names, an object {\"<id>\": name} or a config.json with id2label",
                ))
            }
        };
        let mut names = BTreeMap::new();
        for (key, v) in entries {
            let id: u64 = key
                .parse()
                .map_err(|_| bad(key.clone(), "a class id must be a non-negative integer"))?;
            let name = v
                .as_str()
                .map(first_synonym)
                .filter(|n| !n.is_empty())
                .ok_or_else(|| bad(key.clone(), "expected a non-empty name"))?;
            names.insert(id, name.to_owned());
        }
        if names.is_empty() {
            return Err(bad("<root>".into(), "the label map is empty"));
        }
        Ok(LabelMap {
            names,
            source: path.display().to_string(),
        })
    }

    pub fn name(&self, id: u64) -> Option<&str> {
        self.names.get(&id).map(String::as_str)
    }

    pub fn len(&self) -> usize {
        self.names.len()
    }

    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }
}
