//! `include/refsense_client.h` is what cbindgen makes of `src/ffi.rs` now: a changed struct or
//! signature without a regenerated header fails here. Regenerate with
//! `REFSENSE_BLESS=1 cargo test -p refsense-client --test header`.

use std::path::Path;

#[test]
fn the_committed_header_is_the_generated_one() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_crate(dir)
        .with_config(config)
        .generate()
        .expect("cbindgen parses src/");
    let mut generated = Vec::new();
    bindings.write(&mut generated);
    let generated = String::from_utf8(generated).expect("UTF-8 header");
    let path = dir.join("include/refsense_client.h");
    if std::env::var_os("REFSENSE_BLESS").is_some() {
        std::fs::write(&path, &generated).expect("writing the header");
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "{} differs from what cbindgen makes of src/ffi.rs: regenerate with \
         `REFSENSE_BLESS=1 cargo test -p refsense-client --test header` and commit it",
        path.display()
    );
    for f in [
        "refsense_client_open",
        "refsense_client_fd",
        "refsense_client_publish_pose",
        "REFSENSE_CLIENT_ABI_VERSION",
    ] {
        assert!(generated.contains(f), "{f} missing from the header");
    }
}
