//! Inputs for the readers' property tests: byte-level edits of a real-format file, and JSON
//! values put where a reader expects something else. Every crate's fuzz tests draw from here,
//! so the mutations are the same everywhere.

use proptest::prelude::*;
use serde_json::Value;

/// A byte-level edit: flip, overwrite, insert, delete a range, truncate.
#[derive(Clone, Debug)]
pub enum Edit {
    Flip(usize, u8),
    Insert(usize, Vec<u8>),
    Delete(usize, usize),
    Truncate(usize),
}

pub fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let edit = prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Flip(i, b)),
        (any::<usize>(), proptest::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(i, b)| Edit::Insert(i, b)),
        (any::<usize>(), 1usize..64).prop_map(|(i, n)| Edit::Delete(i, n)),
        any::<usize>().prop_map(Edit::Truncate),
    ];
    proptest::collection::vec(edit, 1..6)
}

pub fn apply(seed: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for e in edits {
        let at = |i: usize, len: usize| if len == 0 { 0 } else { i % len };
        match e {
            Edit::Flip(i, x) if !b.is_empty() => {
                let i = at(*i, b.len());
                b[i] ^= x | 1;
            }
            Edit::Insert(i, x) => {
                let i = at(*i, b.len() + 1);
                b.splice(i..i, x.iter().copied());
            }
            Edit::Delete(i, n) if !b.is_empty() => {
                let i = at(*i, b.len());
                b.drain(i..(i + n).min(b.len()));
            }
            Edit::Truncate(i) => b.truncate(at(*i, b.len() + 1)),
            _ => {}
        }
    }
    b
}

/// A JSON value that readers must cope with where they expect something else.
pub fn odd_value() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<i64>().prop_map(Value::from),
        prop_oneof![
            Just(-1.0),
            Just(0.0),
            Just(1e308),
            Just(-1e-300),
            any::<f64>()
        ]
        .prop_map(|x| serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number)),
        "[a-z0-9_ ]{0,12}".prop_map(Value::String),
        Just(Value::Array(vec![])),
        Just(serde_json::json!([[0, 1], "x", null])),
        Just(serde_json::json!({})),
    ]
}

/// Replaces the value at a random path (walked by the indices in `steps`) with `new`, or
/// removes the field there (a missing field) when the last step says so.
pub fn mutate_json(value: &mut Value, steps: &[usize], new: Value) {
    let Some((&s, rest)) = steps.split_first() else {
        *value = new;
        return;
    };
    match value {
        Value::Array(a) if !a.is_empty() => {
            let n = a.len();
            mutate_json(&mut a[s % n], rest, new)
        }
        Value::Object(o) if !o.is_empty() => {
            let key = o.keys().nth(s % o.len()).expect("in range").clone();
            if rest.is_empty() && s % 7 == 0 {
                o.remove(&key);
            } else {
                mutate_json(o.get_mut(&key).expect("present"), rest, new)
            }
        }
        _ => *value = new,
    }
}

pub fn json_mutation() -> impl Strategy<Value = (Vec<usize>, Value)> {
    (proptest::collection::vec(any::<usize>(), 1..5), odd_value())
}
