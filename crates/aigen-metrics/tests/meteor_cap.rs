//! METEOR's match cap (issue 28): a pair whose candidate matches exceed the aligner's cap is
//! an error naming the item. Its own test binary, so its 340 MB stay out of the peak RSS that
//! `meteor_looping` measures.

use aigen_metrics::meteor::data::{JarData, RawParaphrases, Synonyms};
use aigen_metrics::meteor::Meteor;
use aigen_metrics::TokenizedItem;

fn no_data_meteor() -> Meteor {
    let jar = JarData {
        function_words: Default::default(),
        prefixes: Default::default(),
        synonyms: Synonyms::parse("", ""),
    };
    let raw = RawParaphrases::parse_reader("".as_bytes(), std::path::Path::new("empty")).unwrap();
    Meteor::from_parts(jar, raw)
}

/// Above the aligner's cap (both sentences repeating the same words: here 8.4 million word
/// pairs) scoring is an error naming the item by its key, not an abort for memory.
#[test]
fn a_pair_over_the_match_cap_is_an_error_naming_the_item() {
    use aigen_metrics::meteor::align::{EN, MAX_MATCHES};
    let meteor = no_data_meteor();
    let looping = "the door ".repeat(2060);
    let items = vec![
        TokenizedItem::new("walk down the hall", vec!["walk down the hall"]),
        TokenizedItem::new(looping.trim_end(), vec!["stop", looping.trim_end()]),
    ];
    let keys = vec!["4332_0".to_string(), "loop_7".to_string()];
    let err = meteor
        .score_keyed(&items, Some(&keys), &EN)
        .expect_err("over the cap");
    assert!(err.contains("item `loop_7`"), "{err}");
    assert!(err.contains("reference 2"), "{err}");
    assert!(err.contains(&MAX_MATCHES.to_string()), "{err}");
}
