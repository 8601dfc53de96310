//! Headless Chromium for the end-to-end tests: load a page once with `--dump-dom`, console
//! logging on stderr and a network log, and report everything that says the page did not load
//! cleanly or is not self-contained — console messages (a page without script has none; a
//! script error is one), requests the page made to the network (from Chromium's NetLog, where
//! the browser's own background requests are told apart by their initiator), and references
//! in the loaded DOM to anything outside the page (a `src`, `href` or CSS `url()` that is not a
//! fragment or a `data:` URI, which is also how a missing local file shows: `file://` loads
//! appear in neither log). Plus the PNG checks of a screenshot: decoded size and whether it is
//! blank. The parsers are pure functions, tested here on canned text; `tests/report_render.rs`
//! runs the browser.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

/// Debian's `chromium` package installs the browser here; `CHROMIUM` in the environment
/// overrides it (as it does for `make render`).
pub const CHROMIUM: &str = "/usr/bin/chromium";

/// Where the browser is looked for: `CHROMIUM`, else [`CHROMIUM`].
pub fn chromium_path() -> PathBuf {
    std::env::var_os("CHROMIUM")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(CHROMIUM))
}

/// The browser, when it is installed.
pub fn chromium() -> Option<PathBuf> {
    let p = chromium_path();
    p.is_file().then_some(p)
}

/// The flags of every run: headless, no GPU, no extensions or background services, and a
/// private profile in `work` (concurrent runs with one profile would hand their page to
/// whichever browser started first).
fn base_flags(work: &Path) -> Vec<String> {
    [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-extensions",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--no-default-browser-check",
        "--hide-scrollbars",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([format!("--user-data-dir={}", work.join("profile").display())])
    .collect()
}

/// What one load of a page showed.
#[derive(Debug)]
pub struct PageLoad {
    /// The DOM after the load (`--dump-dom`).
    pub dom: String,
    /// Console messages (uncaught exceptions, `console.*` calls), as Chromium logged them.
    pub console: Vec<String>,
    /// URLs of network requests the page made.
    pub requests: Vec<String>,
    /// Resources the loaded DOM refers to outside itself.
    pub references: Vec<String>,
}

impl PageLoad {
    /// Everything wrong with the load, one line each; empty when the page loaded cleanly.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if !self.dom.contains("<body") {
            p.push("the page did not load: no <body> in the DOM".to_string());
        }
        p.extend(self.console.iter().map(|c| format!("console: {c}")));
        p.extend(self.requests.iter().map(|r| format!("network request: {r}")));
        p.extend(self.references.iter().map(|r| format!("external resource: {r}")));
        p
    }
}

/// `file://` URL of an existing file.
pub fn file_url(p: &Path) -> String {
    let abs = std::fs::canonicalize(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    format!("file://{}", abs.display())
}

/// Load `html` in `chromium` once, with scratch files (profile, NetLog) under `work`.
pub fn load(chromium: &Path, html: &Path, work: &Path) -> PageLoad {
    std::fs::create_dir_all(work).expect("work dir");
    let netlog = work.join("netlog.json");
    let o = Command::new(chromium)
        .args(base_flags(work))
        .arg("--enable-logging=stderr")
        .arg("--v=0")
        .arg(format!("--log-net-log={}", netlog.display()))
        .arg("--window-size=1280,1000")
        .arg("--dump-dom")
        .arg(file_url(html))
        .output()
        .expect("run chromium");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success(),
        "chromium failed on {} ({}):\n{stderr}",
        html.display(),
        o.status
    );
    let dom = String::from_utf8_lossy(&o.stdout).into_owned();
    let log = std::fs::read_to_string(&netlog).unwrap_or_else(|e| panic!("{}: {e}", netlog.display()));
    PageLoad {
        console: console_messages(&stderr),
        requests: page_requests(&log).unwrap_or_else(|e| panic!("{}: {e}", netlog.display())),
        references: external_references(&dom),
        dom,
    }
}

/// The console messages in Chromium's stderr log: lines like
/// `[pid:tid:time:INFO:CONSOLE:1] "Uncaught ReferenceError: f is not defined", source: file:///p.html (1)`.
/// Everything else there (the launcher's shell, D-Bus, sandbox warnings) is the browser's own.
pub fn console_messages(stderr: &str) -> Vec<String> {
    stderr
        .lines()
        .filter_map(|l| {
            let (head, msg) = l.split_once("] ")?;
            (head.starts_with('[') && head.contains(":CONSOLE")).then(|| msg.trim().to_string())
        })
        .collect()
}

/// The URLs the page requested from the network, from a NetLog (`--log-net-log`): every
/// `URL_REQUEST_START_JOB` with an initiator. The browser's own requests (time sync, account
/// checks) have the initiator `not an origin`; a `file://` page's have `null`. Loads of
/// `file://` URLs do not go through the network stack and are not here.
pub fn page_requests(netlog: &str) -> Result<Vec<String>, String> {
    let v: Value = serde_json::from_str(netlog).map_err(|e| format!("not a NetLog: {e}"))?;
    let start = v["constants"]["logEventTypes"]["URL_REQUEST_START_JOB"]
        .as_u64()
        .ok_or("NetLog without the URL_REQUEST_START_JOB event type")?;
    let events = v["events"].as_array().ok_or("NetLog without events")?;
    let mut urls = Vec::new();
    for e in events {
        if e["type"].as_u64() != Some(start) {
            continue;
        }
        let p = &e["params"];
        let (Some(url), Some(initiator)) = (p["url"].as_str(), p["initiator"].as_str()) else {
            continue;
        };
        if initiator != "not an origin" {
            urls.push(url.to_string());
        }
    }
    Ok(urls)
}

/// Attributes that make the browser fetch what they name (`href` of `<a>` is a link, not a
/// load).
const LOADING_ATTRIBUTES: [&str; 7] = [
    "src",
    "href",
    "xlink:href",
    "srcset",
    "poster",
    "data",
    "background",
];

/// A reference the page holds itself: a fragment (`#id`, `url(#grad)`) or a `data:` URI.
fn is_inline(target: &str) -> bool {
    let t = target.trim().trim_matches(['"', '\'']).trim();
    t.is_empty() || t.starts_with('#') || t.to_ascii_lowercase().starts_with("data:")
}

/// References in a serialized DOM to resources outside it: loading attributes of every element
/// but `<a>`, CSS `url(...)` in style sheets and style attributes, and `@import`. Chromium
/// serializes every attribute as `name="value"`.
pub fn external_references(dom: &str) -> Vec<String> {
    let mut refs = Vec::new();
    let mut rest = dom;
    while let Some(i) = rest.find('<') {
        rest = &rest[i + 1..];
        let end = rest.find('>').unwrap_or(rest.len());
        let tag = &rest[..end];
        rest = &rest[end..];
        let name = tag
            .split(|c: char| c.is_whitespace() || c == '/')
            .next()
            .unwrap_or("")
            .to_ascii_lowercase();
        if name.is_empty() || name.starts_with('!') || name.starts_with('?') || name == "a" {
            continue;
        }
        for attr in LOADING_ATTRIBUTES {
            let mut t = tag;
            let key = format!(" {attr}=\"");
            while let Some(j) = t.find(&key) {
                t = &t[j + key.len()..];
                let value = &t[..t.find('"').unwrap_or(t.len())];
                if !is_inline(value) {
                    refs.push(format!("<{name} {attr}=\"{value}\">"));
                }
            }
        }
    }
    let mut t = dom;
    while let Some(j) = t.find("url(") {
        t = &t[j + 4..];
        let value = &t[..t.find(')').unwrap_or(t.len())];
        if !is_inline(value) {
            refs.push(format!("url({value})"));
        }
    }
    if dom.contains("@import") {
        refs.push("@import".to_string());
    }
    refs
}

/// A decoded screenshot, 8-bit RGB.
pub struct Image {
    pub width: u32,
    pub height: u32,
    /// Row-major pixels.
    pub pixels: Vec<[u8; 3]>,
}

impl Image {
    /// Decode a PNG file; an error when it is not a complete, valid PNG.
    pub fn read(p: &Path) -> Result<Image, String> {
        let f = std::fs::File::open(p).map_err(|e| format!("{}: {e}", p.display()))?;
        let mut d = png::Decoder::new(std::io::BufReader::new(f));
        d.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut r = d.read_info().map_err(|e| format!("{}: {e}", p.display()))?;
        let size = r.output_buffer_size().ok_or("image too large")?;
        let mut buf = vec![0; size];
        let info = r
            .next_frame(&mut buf)
            .map_err(|e| format!("{}: {e}", p.display()))?;
        let (w, h) = (info.width, info.height);
        let channels = info.color_type.samples();
        let pixels = buf[..info.buffer_size()]
            .chunks_exact(info.line_size)
            .flat_map(|row| row.chunks_exact(channels).take(w as usize))
            .map(|px| match channels {
                1 | 2 => [px[0]; 3],
                _ => [px[0], px[1], px[2]],
            })
            .collect::<Vec<_>>();
        if pixels.len() != w as usize * h as usize {
            return Err(format!("{}: {} pixels for {w}x{h}", p.display(), pixels.len()));
        }
        Ok(Image {
            width: w,
            height: h,
            pixels,
        })
    }

    /// Standard deviation of the luma over all pixels (0 for a blank image).
    pub fn luma_std(&self) -> f64 {
        let luma = |p: &[u8; 3]| 0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2]);
        let n = self.pixels.len().max(1) as f64;
        let mean = self.pixels.iter().map(luma).sum::<f64>() / n;
        (self.pixels.iter().map(|p| (luma(p) - mean).powi(2)).sum::<f64>() / n).sqrt()
    }

    /// Number of distinct colours (a page of black text on white has few; plots add more).
    pub fn colours(&self) -> usize {
        let mut c: Vec<[u8; 3]> = self.pixels.clone();
        c.sort_unstable();
        c.dedup();
        c.len()
    }

    /// Whether the last `rows` rows are all one colour (the page's background: nothing cut off
    /// at the bottom).
    pub fn bottom_is_plain(&self, rows: u32) -> bool {
        let w = self.width as usize;
        let from = (self.height.saturating_sub(rows)) as usize * w;
        let tail = &self.pixels[from..];
        tail.iter().all(|p| *p == tail[0])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn console_lines_are_told_from_the_browsers_own_noise() {
        let log = "/usr/bin/chromium: 9: [: 24053616640: unexpected operator\n\
            [2320:2357:1212/092017.597507:ERROR:dbus/bus.cc:405] Failed to connect to the bus\n\
            [2444:2444:1212/092018.988927:INFO:CONSOLE:1] \"Uncaught ReferenceError: f is not defined\", source: file:///p.html (1)\n\
            [2444:2444:1212/092018.988960:INFO:CONSOLE:3] \"boom\", source: file:///p.html (3)\n";
        let c = console_messages(log);
        assert_eq!(c.len(), 2, "{c:?}");
        assert!(c[0].starts_with("\"Uncaught ReferenceError"));
        assert!(console_messages("[1:1:0:ERROR:dbus/bus.cc:405] no bus\n").is_empty());
    }

    #[test]
    fn page_requests_exclude_the_browsers_background_requests() {
        let log = r#"{"constants":{"logEventTypes":{"URL_REQUEST_START_JOB":7,"CORS_REQUEST":9}},
            "events":[
             {"type":7,"params":{"initiator":"not an origin","url":"https://accounts.google.com/ListAccounts"}},
             {"type":9,"params":{"url":"https://cdn.example.com/x.css"}},
             {"type":7,"params":{"initiator":"null","url":"https://cdn.example.com/x.css"}},
             {"type":7,"params":{"net_error":-105}}]}"#;
        assert_eq!(page_requests(log).unwrap(), ["https://cdn.example.com/x.css"]);
        assert!(
            page_requests("{\"constants\":{},\"events\":[]").is_err(),
            "truncated log accepted"
        );
    }

    #[test]
    fn external_references_skip_fragments_data_and_links() {
        let dom = r##"<html><head><style>p{background:url(data:image/png;base64,AA)}</style></head><body>
            <a href="https://example.org/paper">paper</a>
            <svg xmlns="http://www.w3.org/2000/svg"><use href="#m"></use><rect fill="url(#g)"></rect></svg>
            <img src="data:image/png;base64,AA"></body></html>"##;
        assert!(
            external_references(dom).is_empty(),
            "{:?}",
            external_references(dom)
        );
        let bad = r#"<html><head><link rel="stylesheet" href="https://cdn.example.com/x.css">
            <style>@import "y.css"; b{background:url('bg.png')}</style></head><body>
            <img src="missing.png"><script src="app.js"></script><image xlink:href="p.png"/></body></html>"#;
        let r = external_references(bad);
        for want in ["x.css", "missing.png", "app.js", "p.png", "bg.png", "@import"] {
            assert!(r.iter().any(|x| x.contains(want)), "{want} not found in {r:?}");
        }
    }
}
