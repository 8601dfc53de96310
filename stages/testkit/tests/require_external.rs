//! `external()` through the environment, in a test binary of its own (a single test) so that
//! setting `DHCAL_REQUIRE_EXTERNAL` and `DHCAL_SHARED` here reaches no other test: a missing
//! file is None without the variable and a panic naming the file with it; a present one is
//! found through `DHCAL_SHARED`.

use dhcal_testkit::{external, REQUIRE_VAR, SHARED_VAR};

#[test]
fn a_missing_external_file_is_none_locally_and_a_panic_when_required() {
    let root = dhcal_testkit::workspace_root();
    std::env::set_var(SHARED_VAR, &root);
    assert_eq!(external("Cargo.toml"), Some(root.join("Cargo.toml")));

    std::env::remove_var(REQUIRE_VAR);
    assert_eq!(external("no-such-file.json"), None);

    std::env::set_var(REQUIRE_VAR, "1");
    let e = std::panic::catch_unwind(|| external("no-such-file.json")).unwrap_err();
    let msg = e.downcast_ref::<String>().expect("a formatted panic message");
    assert!(msg.contains("no-such-file.json is absent"), "{msg}");
    // A present file is still found when required.
    assert_eq!(external("Cargo.toml"), Some(root.join("Cargo.toml")));

    std::env::set_var(REQUIRE_VAR, "0");
    assert_eq!(external("no-such-file.json"), None);
}
