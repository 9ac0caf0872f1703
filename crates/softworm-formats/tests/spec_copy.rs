//! `docs/formats.md` is the repository's copy of the design card's format specification
//! (`shared/formats/README.md` beside the checkout, where the project is developed): where
//! the original is present, the copy must say the same.

#[test]
fn the_formats_copy_matches_the_design_cards_specification() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let copy = std::fs::read_to_string(root.join("docs/formats.md")).expect("docs/formats.md");
    let Ok(original) = std::fs::read_to_string(root.join("../shared/formats/README.md")) else {
        println!("skipped: no ../shared/formats/README.md beside this checkout to compare with");
        return;
    };
    // The copy adds one quoted paragraph after the title; everything else is verbatim.
    let body: String = copy
        .lines()
        .filter(|l| !l.starts_with('>'))
        .collect::<Vec<_>>()
        .join("\n");
    let squash = |s: &str| s.split_whitespace().collect::<Vec<_>>().join(" ");
    assert_eq!(squash(&body), squash(&original));
}
