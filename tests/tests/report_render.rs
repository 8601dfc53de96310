//! End-to-end: the demo's report.html in headless Chromium (Debian's `chromium` package).
//! `make render` on the demo must write a complete full-page report.png that is not blank, and
//! the page must load without console messages, without network requests and without
//! references to anything outside itself, with its tables and SVG plots in the DOM. The same
//! checks must catch a page with a broken script, an external style sheet or image, or a
//! missing local file, and a blank render; and `make render` without a browser must fail
//! saying how to install one and leave no PNG. Without /usr/bin/chromium the browser cases
//! print why they skip, or fail where `DHCAL_REQUIRE_EXTERNAL=1` (CI installs it in `.ci/run`).

use std::path::{Path, PathBuf};
use std::process::Command;

use dhcal_e2e::browser::{self, Image};
use dhcal_e2e::*;

/// The browser, or None after a SKIP line when it is not installed (a failure under
/// DHCAL_REQUIRE_EXTERNAL=1, as in CI, which installs it).
fn chromium_or_skip() -> Option<PathBuf> {
    let c = browser::chromium();
    if c.is_none() {
        dhcal_testkit::absent(
            &format!("{} is not installed", browser::chromium_path().display()),
            "apt-get install chromium, or set CHROMIUM to the browser",
        );
    }
    c
}

/// A minimal page in the report's style: inline CSS, a table and an inline SVG, `extra` at the
/// end of its body.
fn page(dir: &Path, name: &str, extra: &str) -> PathBuf {
    let p = dir.join(name);
    let html = format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>t</title>\
         <style>body{{margin:2rem}}td{{border:1px solid #888}}</style></head><body>\
         <h1>Report</h1><table><tr><th>point</th><td>1.234</td></tr></table>\
         <svg xmlns=\"http://www.w3.org/2000/svg\" width=\"320\" height=\"120\">\
         <rect width=\"320\" height=\"120\" fill=\"#4a90d9\"/><circle cx=\"60\" cy=\"60\" r=\"30\" fill=\"#d94a4a\"/></svg>\
         {extra}</body></html>\n"
    );
    std::fs::write(&p, html).expect("write page");
    p
}

fn render(html: &Path, png: &Path, chromium: &str) -> std::process::Output {
    Command::new("bash")
        .arg(repo_root().join("pipelines/render.sh"))
        .arg(html)
        .arg(png)
        .env("CHROMIUM", chromium)
        .output()
        .expect("run render.sh")
}

#[test]
fn demo_report_renders_and_loads_without_errors() {
    let Some(chromium) = chromium_or_skip() else {
        return;
    };
    let dir = scratch("render");
    let out = dir.join("out");
    let o = make("render", "demo", &out);
    assert!(
        o.status.success(),
        "make render failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let demo = out.join("demo");

    let load = browser::load(&chromium, &demo.join("report.html"), &dir.join("load"));
    let problems = load.problems();
    assert!(
        problems.is_empty(),
        "report.html did not load cleanly:\n{problems:#?}"
    );
    let count = |s: &str| load.dom.matches(s).count();
    assert!(count("<table") >= 2, "expected Tables 4 and 5 in the DOM");
    assert!(count("<svg") >= 2, "expected the SVG plots in the DOM");
    assert!(load.dom.contains("Table 4") && load.dom.contains("Table 5"));

    let img = Image::read(&demo.join("report.png")).expect("report.png is a valid PNG");
    assert_eq!(img.width, 1280, "window width");
    assert!(
        img.height > 2000,
        "report.png is {} px tall: not the whole page",
        img.height
    );
    assert!(
        img.luma_std() > 10.0,
        "report.png is blank (luma std {:.2})",
        img.luma_std()
    );
    assert!(
        img.colours() > 50,
        "report.png has {} colours: no plots rendered?",
        img.colours()
    );
    assert!(
        img.bottom_is_plain(8),
        "the page runs past the bottom of report.png"
    );
    let leftovers: Vec<_> = std::fs::read_dir(&demo)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(".render."))
        .collect();
    assert!(leftovers.is_empty(), "render left {leftovers:?}");

    // report.png is an artefact like the others: nothing to do the second time.
    let q = make("render", "demo", &out);
    let text = String::from_utf8_lossy(&q.stdout);
    assert!(
        text.contains("Nothing to be done"),
        "second make render did work:\n{text}"
    );
}

#[test]
fn broken_pages_and_blank_renders_are_detected() {
    let Some(chromium) = chromium_or_skip() else {
        return;
    };
    let dir = scratch("render-broken");

    // The control: the page without faults loads cleanly.
    let good = page(&dir, "good.html", "");
    let l = browser::load(&chromium, &good, &dir.join("good"));
    assert!(l.problems().is_empty(), "{:#?}", l.problems());
    assert!(l.dom.contains("<svg") && l.dom.contains("<table"));

    let cases = [
        ("script.html", "<script>drawPlots();</script>", "ReferenceError"),
        (
            "stylesheet.html",
            "<link rel=\"stylesheet\" href=\"https://cdn.example.invalid/report.css\">",
            "network request: https://cdn.example.invalid/report.css",
        ),
        (
            "image.html",
            "<img src=\"http://example.invalid/logo.png\">",
            "network request: http://example.invalid/logo.png",
        ),
        (
            "missing.html",
            "<img src=\"plots/missing.png\">",
            "external resource: <img src=\"plots/missing.png\">",
        ),
    ];
    for (name, fault, want) in cases {
        let p = page(&dir, name, fault);
        let l = browser::load(&chromium, &p, &dir.join(name.trim_end_matches(".html")));
        let problems = l.problems();
        assert!(
            problems.iter().any(|x| x.contains(want)),
            "{name}: `{fault}` not detected (want {want:?}); problems: {problems:#?}"
        );
    }

    // The screenshot checks: the good page renders with colour, an empty one is blank.
    let o = render(&good, &dir.join("good.png"), &chromium.display().to_string());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let img = Image::read(&dir.join("good.png")).expect("good.png");
    assert!(img.luma_std() > 10.0 && img.colours() > 3);
    let empty = dir.join("empty.html");
    std::fs::write(&empty, "<!DOCTYPE html><html><body></body></html>").unwrap();
    let o = render(&empty, &dir.join("empty.png"), &chromium.display().to_string());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let img = Image::read(&dir.join("empty.png")).expect("empty.png");
    assert!(
        img.luma_std() < 1.0 && img.colours() == 1,
        "an empty page is not blank?"
    );
    // A truncated PNG is refused.
    let bytes = std::fs::read(dir.join("good.png")).unwrap();
    std::fs::write(dir.join("half.png"), &bytes[..bytes.len() / 2]).unwrap();
    assert!(Image::read(&dir.join("half.png")).is_err(), "half a PNG decoded");
}

#[test]
fn render_without_chromium_says_how_to_install_it() {
    let dir = scratch("render-no-chromium");
    let html = page(&dir, "report.html", "");
    let png = dir.join("report.png");
    let o = render(&html, &png, "/nonexistent/chromium");
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("apt-get install chromium"), "{err}");
    assert!(!png.exists(), "a PNG without a browser");
}
