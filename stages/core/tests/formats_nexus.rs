//! Tests of the Nexus CSV reader (`dhcal_core::formats::nexus_csv`): the real pyomeca export's
//! counts, every layout variant of issue 4 item 3 on small inline files, and the errors a
//! truncated or malformed file must give (each naming its line).

mod formats_support;

use std::io::Cursor;
use std::path::{Path, PathBuf};

use dhcal_core::formats::{MarkerFrame, MarkerHeader, NexusReader};
use dhcal_core::Error;
use formats_support::cpu_seconds;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn read_str(text: &str) -> Result<(MarkerHeader, Vec<MarkerFrame>), Error> {
    let r = NexusReader::from_reader("test.csv", Cursor::new(text.as_bytes().to_vec()))?;
    let h = r.header().clone();
    let frames = r.collect::<Result<Vec<_>, _>>()?;
    Ok((h, frames))
}

fn input_err(text: &str) -> (String, String) {
    match read_str(text) {
        Err(Error::Input {
            file,
            location,
            message,
        }) => {
            assert_eq!(file, "test.csv");
            (location, message)
        }
        Err(e) => panic!("expected an input error, got {e}"),
        Ok((_, f)) => panic!("expected an error, read {} frames", f.len()),
    }
}

const SMALL: &str = "Trajectories\n100\n,,S:A,,,S:B,,\nFrame,Sub Frame,X,Y,Z,X,Y,Z\n,,mm,mm,mm,mm,mm,mm\n\
1,0,1,2,3,4,5,6\n2,0,,,,7,8,9\n3,0,0,0,0,NaN,11,12\n";

fn check_small(h: &MarkerHeader, f: &[MarkerFrame]) {
    assert_eq!(h.rate_hz, 100.0);
    assert_eq!(h.markers, vec!["S:A", "S:B"]);
    assert_eq!(h.first_frame, 1);
    assert_eq!(h.units_to_m, 0.001);
    assert_eq!(f.len(), 3);
    assert_eq!(f[0].frame, 1);
    assert_eq!(f[0].positions_m[0], Some([0.001, 0.002, 0.003]));
    assert_eq!(f[0].positions_m[1], Some([0.004, 0.005, 0.006]));
    assert_eq!(f[1].positions_m[0], None);
    assert_eq!(f[1].positions_m[1], Some([0.007, 0.008, 0.009]));
    assert_eq!(
        f[2].positions_m,
        vec![None, None],
        "all-zero and NaN samples are missing"
    );
}

#[test]
fn pyomeca_markers_csv_counts() {
    let r = NexusReader::open(&fixture("pyomeca-nexus/markers.csv")).unwrap();
    let h = r.header().clone();
    assert_eq!(h.rate_hz, 100.0);
    assert_eq!(h.markers.len(), 51);
    assert_eq!(h.markers[0], "boite:gauche_ext");
    assert_eq!(h.markers.iter().filter(|m| m.starts_with("boite:")).count(), 8);
    assert_eq!(h.markers.iter().filter(|m| m.starts_with("Daphnee:")).count(), 43);
    assert_eq!(h.first_frame, 1);
    assert_eq!(h.units_to_m, 0.001);
    let mut frames = 0;
    let mut missing = 0;
    for (expect, f) in (1..).zip(r) {
        let f = f.unwrap();
        assert_eq!(f.frame, expect);
        assert_eq!(f.sub_frame, 0);
        assert_eq!(f.positions_m.len(), 51);
        missing += f.positions_m.iter().filter(|p| p.is_none()).count();
        frames += 1;
    }
    assert_eq!(frames, 580);
    assert_eq!(missing, 305);
}

#[test]
fn pyomeca_devices_section_before_and_after_trajectories() {
    let Some(analogs) = dhcal_testkit::external("data/external/pyomeca-nexus/analogs.csv") else {
        return;
    };
    let analogs = std::fs::read(analogs).unwrap();
    let markers = std::fs::read(fixture("pyomeca-nexus/markers.csv")).unwrap();
    // A Devices-only file has no trajectories.
    let e = NexusReader::from_reader("analogs.csv", Cursor::new(analogs.clone()))
        .err()
        .unwrap();
    assert!(e.to_string().contains("without a Trajectories section"), "{e}");
    for (first, second) in [(&analogs, &markers), (&markers, &analogs)] {
        let mut both = first.clone();
        both.extend_from_slice(b"\r\n");
        both.extend_from_slice(second);
        let r = NexusReader::from_reader("both.csv", Cursor::new(both)).unwrap();
        assert_eq!(r.header().markers.len(), 51);
        let frames: Vec<_> = r.collect::<Result<_, _>>().unwrap();
        assert_eq!(frames.len(), 580);
        let missing: usize = frames
            .iter()
            .map(|f| f.positions_m.iter().filter(|p| p.is_none()).count())
            .sum();
        assert_eq!(missing, 305);
    }
}

#[test]
fn plain_lf() {
    let (h, f) = read_str(SMALL).unwrap();
    check_small(&h, &f);
}

#[test]
fn crlf() {
    let (h, f) = read_str(&SMALL.replace('\n', "\r\n")).unwrap();
    check_small(&h, &f);
}

#[test]
fn bom_and_leading_comma_only_rows() {
    let text = format!("\u{feff},,,,,,,\n,,,,,,,\n{SMALL}");
    let (h, f) = read_str(&text).unwrap();
    check_small(&h, &f);
}

#[test]
fn padded_header_rows() {
    let text = "Trajectories,,,,,,,,,\n100,,,,,,,,,\n,,S:A,,,S:B,,,,\nFrame,Sub Frame,X,Y,Z,X,Y,Z,,\n,,mm,mm,mm,mm,mm,mm,,\n\
1,0,1,2,3,4,5,6,,\n2,0,,,,7,8,9,,\n3,0,0,0,0,NaN,11,12,,\n";
    let (h, f) = read_str(text).unwrap();
    check_small(&h, &f);
}

#[test]
fn sections_in_any_order() {
    let devices = "Devices\n2000\n,,Force Plate,,\nFrame,Sub Frame,Fx,Fy,Fz\n,,N,N,N\n1,0,1,2,3\n1,1,1,2,3\n";
    let outputs = "Model Outputs\n100\n,,S:LKneeAngles,,\nFrame,Sub Frame,X,Y,Z\n,,deg,deg,deg\n1,0,1,2,3\n";
    for text in [
        format!("{devices}\n{SMALL}\n{outputs}"),
        format!("{outputs}\n{devices}\n{SMALL}"),
        format!("{SMALL}\n{devices}\n{outputs}"),
        format!("{devices},,,,\n{SMALL},,,,,,,\n{outputs}"),
    ] {
        let (h, f) = read_str(&text).unwrap();
        check_small(&h, &f);
    }
}

#[test]
fn blank_line_ends_the_section() {
    let text = format!("{SMALL}\n4,0,1,1,1,1,1,1\n");
    let (h, f) = read_str(&text).unwrap();
    check_small(&h, &f);
}

#[test]
fn tab_delimited_txt() {
    let (h, f) = read_str(&SMALL.replace(',', "\t")).unwrap();
    check_small(&h, &f);
    let (h, f) = read_str(&SMALL.replace(',', "\t").replace('\n', "\r\n")).unwrap();
    check_small(&h, &f);
}

#[test]
fn velocity_and_acceleration_columns_are_skipped() {
    let text = "Trajectories\n100\n,,S:A,,,,,,,,,S:B,,\n\
Frame,Sub Frame,X,Y,Z,X',Y',Z',X'',Y'',Z'',X,Y,Z\n,,mm,mm,mm,mm/s,mm/s,mm/s,mm/s^2,mm/s^2,mm/s^2,mm,mm,mm\n\
1,0,1,2,3,,,,,,,4,5,6\n2,0,,,,,,,,,,7,8,9\n3,0,0,0,0,1,1,1,1,1,1,NaN,11,12\n";
    let (h, f) = read_str(text).unwrap();
    check_small(&h, &f);
    let bad = text.replace(",,S:A,,,,,,,,,S:B,,", ",,S:A,,,,,,,,,,,");
    let (loc, msg) = input_err(&bad);
    assert_eq!(loc, "line 3");
    assert!(
        msg.contains("column 12: expected the name of the marker"),
        "{msg}"
    );
    let bad = text.replace("X'',Y'',Z''", "X'',Q,Z''");
    let (loc, msg) = input_err(&bad);
    assert_eq!(loc, "line 3");
    assert!(msg.contains("column 10: expected a derivative column"), "{msg}");
}

#[test]
fn other_units() {
    let (h, f) = read_str(&SMALL.replace("mm", "m")).unwrap();
    assert_eq!(h.units_to_m, 1.0);
    assert_eq!(f[0].positions_m[0], Some([1.0, 2.0, 3.0]));
    let (h, f) = read_str(&SMALL.replace("mm", "cm")).unwrap();
    assert_eq!(h.units_to_m, 0.01);
    assert_eq!(f[1].positions_m[1], Some([0.07, 0.08, 0.09]));
    let (loc, msg) = input_err(&SMALL.replace("mm", "in"));
    assert_eq!(loc, "line 5");
    assert!(msg.contains("mm, cm or m"), "{msg}");
}

#[test]
fn no_data_rows_is_refused() {
    // A header and no frames is no recording: refused, not ingested as an empty one.
    let text: String = SMALL.lines().take(5).map(|l| format!("{l}\n")).collect();
    let (loc, msg) = input_err(&text);
    assert_eq!(loc, "line 5");
    assert!(msg.contains("no frames"), "{msg}");
    let (loc, _) = input_err(&format!("{text},,,,\n"));
    assert_eq!(loc, "line 6");
}

#[test]
fn a_bom_is_accepted_latin1_is_refused_and_binary_is_not_echoed() {
    let (h, f) = read_str(&format!("\u{feff}{SMALL}")).unwrap();
    assert_eq!((h.markers.len(), f.len()), (2, 3));
    // Latin-1 "ä" (0xe4) in a marker name: refused naming the line, not turned into U+FFFD.
    let bytes = SMALL.replacen("S:A", "S:M\u{e4}rker", 1);
    let latin1: Vec<u8> = bytes.chars().map(|c| c as u32 as u8).collect();
    let r = NexusReader::from_reader("test.csv", Cursor::new(latin1));
    let Err(Error::Input {
        location, message, ..
    }) = r
    else {
        panic!("a Latin-1 file was read");
    };
    assert_eq!(location, "line 3");
    assert!(message.contains("not UTF-8"), "{message}");
    assert!(message.contains("\\xe4"), "{message}");
    // Control characters of a binary file are escaped in the message.
    let mut junk = b"Tra\x1b[2J\x07jectories\x00".to_vec();
    junk.extend_from_slice(b"\n1,2\n");
    let Err(e) = NexusReader::from_reader("test.csv", Cursor::new(junk)) else {
        panic!("junk was read");
    };
    let msg = e.to_string();
    assert!(
        !msg.chars().any(|c| c.is_control()),
        "raw control characters in {msg:?}"
    );
    assert!(msg.contains("\\u{1b}[2J\\u{7}"), "{msg}");
}

#[test]
fn single_gap_cell_is_missing() {
    let text = SMALL.replace("1,0,1,2,3,", "1,0,1,,3,");
    let (_, f) = read_str(&text).unwrap();
    assert_eq!(f[0].positions_m[0], None);
}

#[test]
fn truncated_file_names_the_line() {
    // Cut inside the last row: too few columns.
    let cut = &SMALL[..SMALL.len() - 6];
    let (loc, msg) = input_err(cut);
    assert_eq!(loc, "line 8");
    assert!(msg.contains("expected 8 columns"), "{msg}");
    // Cut inside the last number: the row has no line ending.
    let cut = &SMALL[..SMALL.len() - 2];
    let (loc, msg) = input_err(cut);
    assert_eq!(loc, "line 8");
    assert!(msg.contains("truncated"), "{msg}");
    // Cut inside the header.
    let (loc, msg) = input_err("Trajectories\n100\n,,S:A,,\n");
    assert_eq!(loc, "line 3");
    assert!(msg.contains("Frame,Sub Frame"), "{msg}");
}

#[test]
fn non_numeric_cell_names_line_and_column() {
    let text = SMALL.replace("7,8,9", "7,eight,9");
    let (loc, msg) = input_err(&text);
    assert_eq!(loc, "line 7");
    assert!(msg.contains("column 7 (S:B Y)"), "{msg}");
    assert!(msg.contains("\"eight\""), "{msg}");
    let text = SMALL.replace("2,0,,,,", "two,0,,,,");
    let (loc, msg) = input_err(&text);
    assert_eq!(loc, "line 7");
    assert!(msg.contains("Frame"), "{msg}");
}

#[test]
fn missing_units_row() {
    let text = SMALL.replace(",,mm,mm,mm,mm,mm,mm\n", "");
    let (loc, msg) = input_err(&text);
    assert_eq!(loc, "line 5");
    assert!(msg.contains("units row"), "{msg}");
}

#[test]
fn header_errors() {
    let (loc, msg) = input_err("");
    assert_eq!(loc, "line 0");
    assert!(msg.contains("Trajectories"), "{msg}");
    let (loc, msg) = input_err("1,2,3\n");
    assert_eq!(loc, "line 1");
    assert!(msg.contains("section name"), "{msg}");
    let (loc, msg) = input_err(&SMALL.replace("100\n", "fast\n"));
    assert_eq!(loc, "line 2");
    assert!(msg.contains("frame rate"), "{msg}");
    let (loc, msg) = input_err(&SMALL.replace(",,S:A,,,S:B,,", ",,S:A,,,,,"));
    assert_eq!(loc, "line 3");
    assert!(msg.contains("column 6: expected the name of the marker"), "{msg}");
    let (loc, msg) = input_err(&SMALL.replace("X,Y,Z\n", "X,Y\n"));
    assert_eq!(loc, "line 4");
    assert!(msg.contains("column 8: expected Z under marker \"S:B\""), "{msg}");
    let (loc, msg) = input_err(&SMALL.replace(",,mm,mm,mm,mm,mm,mm", ",,mm,mm,mm,m,m,m"));
    assert_eq!(loc, "line 5");
    assert!(msg.contains("one unit"), "{msg}");
}

#[test]
fn row_errors() {
    let (loc, msg) = input_err(&SMALL.replace("4,5,6\n", "4,5,6,7\n"));
    assert_eq!(loc, "line 6");
    assert!(msg.contains("after the last column of the header"), "{msg}");
    let (loc, msg) = input_err(&SMALL.replace("3,0,0,0,0", "2,0,0,0,0"));
    assert_eq!(loc, "line 8");
    assert!(msg.contains("increasing"), "{msg}");
    let mut bytes = SMALL.as_bytes().to_vec();
    let at = SMALL.find("7,8,9").unwrap();
    bytes[at] = 0xff;
    let e = NexusReader::from_reader("test.csv", Cursor::new(bytes))
        .unwrap()
        .collect::<Result<Vec<_>, _>>()
        .unwrap_err();
    assert!(e.to_string().contains("line 7"), "{e}");
}

#[test]
fn iterator_stops_after_an_error() {
    let text = SMALL.replace("7,8,9", "7,x,9");
    let r = NexusReader::from_reader("test.csv", Cursor::new(text.into_bytes())).unwrap();
    let items: Vec<_> = r.collect();
    assert_eq!(items.len(), 2);
    assert!(items[0].is_ok());
    assert!(items[1].is_err());
}

/// Throughput of the reader on a generated export (`DHCAL_NEXUS_BENCH_MB`, default 200 MB).
/// Not a timed assertion: it prints MB/s. Run with
/// `cargo test --release -p dhcal-core --test formats_nexus -- --ignored --nocapture throughput`.
#[test]
#[ignore]
fn throughput() {
    use std::io::Write;
    let mb: usize = std::env::var("DHCAL_NEXUS_BENCH_MB")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let path = std::env::temp_dir().join(format!("dhcal-nexus-bench-{}.csv", std::process::id()));
    let n = 40;
    {
        let mut w = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        write!(w, "Trajectories\r\n100\r\n,").unwrap();
        for k in 0..n {
            write!(w, ",S:M{k},,").unwrap();
        }
        write!(w, "\r\nFrame,Sub Frame").unwrap();
        for _ in 0..n {
            write!(w, ",X,Y,Z").unwrap();
        }
        write!(w, "\r\n,").unwrap();
        for _ in 0..n {
            write!(w, ",mm,mm,mm").unwrap();
        }
        write!(w, "\r\n").unwrap();
        let mut frame = 1u64;
        let mut written = 0usize;
        let mut line = String::new();
        while written < mb << 20 {
            line.clear();
            line.push_str(&format!("{frame},0"));
            for k in 0..n {
                if (frame as usize + k) % 97 == 0 {
                    line.push_str(",,,");
                } else {
                    let x = (frame as f64 * 0.37 + k as f64 * 13.1).sin() * 812.345678;
                    line.push_str(&format!(",{x:.6},{:.6},{:.6}", x * 0.5 - 11.0, 1000.0 + x));
                }
            }
            line.push_str("\r\n");
            w.write_all(line.as_bytes()).unwrap();
            written += line.len();
            frame += 1;
        }
    }
    let bytes = std::fs::metadata(&path).unwrap().len() as f64;
    let cpu0 = cpu_seconds();
    let t = std::time::Instant::now();
    let r = NexusReader::open(&path).unwrap();
    let mut frames = 0usize;
    let mut missing = 0usize;
    for f in r {
        let f = f.unwrap();
        frames += 1;
        missing += f.positions_m.iter().filter(|p| p.is_none()).count();
    }
    let s = t.elapsed().as_secs_f64();
    let cpu = cpu_seconds().zip(cpu0).map(|(b, a)| b - a);
    std::fs::remove_file(&path).ok();
    eprintln!(
        "nexus_csv: {:.0} MB in {s:.2} s = {:.0} MB/s wall, {} ({frames} frames, {missing} gaps)",
        bytes / 1e6,
        bytes / 1e6 / s,
        cpu.map_or("CPU time unknown".into(), |c| format!(
            "{:.0} MB/s of CPU time",
            bytes / 1e6 / c
        ))
    );
}

/// Two marker columns of one name (audit: two `Robot:B1`) are refused on the names row, naming
/// both columns; so are duplicates behind derivative columns. Distinct names still read.
#[test]
fn duplicate_marker_name_is_refused() {
    let dup = SMALL.replace("S:B", "S:A");
    let (loc, msg) = input_err(&dup);
    assert_eq!(loc, "line 3");
    assert!(
        msg.contains("\"S:A\"") && msg.contains("appears twice") && msg.contains("columns 3 and 6"),
        "{msg}"
    );
    let with_derivatives = "Trajectories\n100\n,,R:B1,,,,,,R:B1,,\nFrame,Sub Frame,X,Y,Z,X',Y',Z',X,Y,Z\n\
,,mm,mm,mm,mm/s,mm/s,mm/s,mm,mm,mm\n1,0,1,2,3,0,0,0,4,5,6\n";
    let (loc, msg) = input_err(with_derivatives);
    assert_eq!(loc, "line 3");
    assert!(
        msg.contains("\"R:B1\"") && msg.contains("columns 3 and 9"),
        "{msg}"
    );
    let (h, f) = read_str(SMALL).unwrap();
    check_small(&h, &f);
}
