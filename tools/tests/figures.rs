//! The committed documents' tables of figures are what the committed result files give:
//! a result file changed without `mroi figures` run fails this test.

use std::path::Path;

#[test]
fn the_documents_tables_match_the_committed_result_files() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    if let Err(message) = mroi_tools::figures::update(&root, true) {
        panic!("{message}");
    }
}
