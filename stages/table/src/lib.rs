//! dhcal-table: where the board's cavities are in the robot base frame.
//!
//! The board and the robot base carry markers whose positions are known in their own frames
//! (board.json, session.json). Both stand still during a recording, so each marker is averaged
//! over every frame it was seen in (streaming: one running sum per marker). A least-squares rigid
//! fit (Kabsch/Umeyama without scale) registers board -> Vicon and base -> Vicon; a cavity `c` of
//! the board is then `T_base^-1 T_board c` in the base frame. A marker that is missing, that
//! moved, or whose registration residual is above the session's tolerance is an input error
//! naming it. Before any of that the layouts are checked (`Board::check`, `Session::check`,
//! [`check_markers`]): a negative or non-finite `cavity_sigma_m`, and a marker name or cavity id
//! used twice (in the board, in the session's base markers, or by both), are refused naming
//! both entries — a duplicate name would otherwise pair one recorded marker with two layout
//! points and show up only as a baffling registration residual.

use std::collections::BTreeMap;
use std::path::Path;

use dhcal_core::artefact::{self, Provenance};
use dhcal_core::cavities::{BaseCavity, Cavities, MarkerMean, Registration, SCHEMA};
use dhcal_core::mcap_io::{MarkerMsg, Stream, StreamReader};
use dhcal_core::registration::rigid_fit;
use dhcal_core::session::{Board, NamedPoint, Session};
use dhcal_core::{Error, Result};
use nalgebra::{Rotation3, Vector3};

fn xyz(p: &[f64; 3]) -> String {
    format!("[{}, {}, {}] m", p[0], p[1], p[2])
}

/// Every marker the registrations use is one marker of the recording, so a board marker must
/// not share its name with a base marker of the session (`session_file` names session.json);
/// each list's own names are unique already ([`Board::check`], [`Session::check`]).
pub fn check_markers(board: Option<(&Board, &Path)>, session: &Session, session_file: &str) -> Result<()> {
    let base = &session.markers.base;
    let Some((board, path)) = board else {
        return Ok(());
    };
    for (i, m) in board.markers.iter().enumerate() {
        if let Some(j) = base.iter().position(|b| b.name == m.name) {
            return Err(Error::input(
                path,
                format!("field markers[{i}].name"),
                format!(
                    "marker {:?} (markers[{i}], at {} on the board) is also base marker \
                     markers.base[{j}] of {session_file} (at {} on the base); expected board \
                     and base markers to have distinct names",
                    m.name,
                    xyz(&m.position_m),
                    xyz(&base[j].position_m)
                ),
            ));
        }
    }
    Ok(())
}

struct Acc {
    sum: Vector3<f64>,
    sum_sq: f64,
    n: u64,
}

/// Register the model points `model` (their frame is `from`) against the averaged markers.
fn register(
    file: &str,
    from: &str,
    model: &[NamedPoint],
    means: &BTreeMap<String, MarkerMean>,
    tolerance_m: f64,
) -> Result<Registration> {
    let a: Vec<Vector3<f64>> = model.iter().map(|m| Vector3::from(m.position_m)).collect();
    let b: Vec<Vector3<f64>> = model
        .iter()
        .map(|m| Vector3::from(means[&m.name].mean_m))
        .collect();
    let (r, t) = rigid_fit(&a, &b).ok_or_else(|| {
        Error::input(
            file,
            format!("{from} markers"),
            "the markers are collinear or fewer than three; expected three or more spread out",
        )
    })?;
    let mut residuals = BTreeMap::new();
    let mut ss = 0.0;
    let mut worst = (String::new(), 0.0f64);
    for (m, (p, q)) in model.iter().zip(a.iter().zip(&b)) {
        let e = (r * p + t - q).norm();
        ss += e * e;
        if e > worst.1 {
            worst = (m.name.clone(), e);
        }
        residuals.insert(m.name.clone(), e);
    }
    let rms = (ss / a.len() as f64).sqrt();
    if rms > tolerance_m {
        return Err(Error::input(
            file,
            format!("marker {}", worst.0),
            format!(
                "the {from} registration residual is {:.3} mm RMS (marker {} is {:.3} mm off), above the \
                 tolerance of {:.3} mm: is the marker where the layout says, or was it bumped?",
                rms * 1e3,
                worst.0,
                worst.1 * 1e3,
                tolerance_m * 1e3
            ),
        ));
    }
    let rot = Rotation3::from_matrix_unchecked(r);
    let (roll, pitch, yaw) = rot.euler_angles();
    Ok(Registration {
        from: from.to_string(),
        to: "vicon".to_string(),
        rotation: [0, 1, 2].map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]),
        rpy_deg: [roll.to_degrees(), pitch.to_degrees(), yaw.to_degrees()],
        translation_m: t.into(),
        rms_residual_m: rms,
        residuals_m: residuals,
    })
}

/// Run the stage. Without a board (`board_path` `None`, `--base-only`) only the robot base is
/// registered: what a closed-loop run needs to put the tool marker in the base frame, with the
/// board out of view or away; the document then has no cavities.
pub fn run(board_path: Option<&Path>, mocap_path: &Path, session_path: &Path, output: &Path) -> Result<()> {
    let mut inputs = vec![mocap_path, session_path];
    inputs.extend(board_path);
    artefact::check_output_not_input(output, &inputs)?;
    let board = board_path.map(Board::read).transpose()?;
    let session = Session::read(session_path)?;
    check_markers(
        board.as_ref().zip(board_path),
        &session,
        &session_path.display().to_string(),
    )?;
    let mocap_file = mocap_path.display().to_string();
    let reader: StreamReader<_, MarkerMsg> = StreamReader::open(mocap_path, Stream::Markers)?;
    let names = reader.names("markers")?;
    let board_markers: &[NamedPoint] = board.as_ref().map_or(&[], |b| &b.markers);
    let wanted: Vec<&NamedPoint> = board_markers.iter().chain(&session.markers.base).collect();
    let which = if board.is_some() {
        "every board and base marker"
    } else {
        "every base marker of session.json (a base-only registration)"
    };
    let mut cols = Vec::new();
    for m in &wanted {
        let i = names.iter().position(|n| *n == m.name).ok_or_else(|| {
            Error::input(
                &mocap_file,
                format!("marker {}", m.name),
                format!(
                    "missing: the recording has no marker {:?} (it has {}); expected {which}",
                    m.name,
                    names.join(", ")
                ),
            )
        })?;
        cols.push(i);
    }
    let mut acc: Vec<Acc> = cols
        .iter()
        .map(|_| Acc {
            sum: Vector3::zeros(),
            sum_sq: 0.0,
            n: 0,
        })
        .collect();
    // Shift by the first sample of each marker so the spread is computed without cancellation.
    let mut origin: Vec<Option<Vector3<f64>>> = vec![None; cols.len()];
    for item in reader {
        let (_, msg) = item?;
        if msg.positions_m.len() != names.len() {
            return Err(Error::input(
                &mocap_file,
                format!("frame {}", msg.frame),
                format!(
                    "expected {} marker entries, got {}",
                    names.len(),
                    msg.positions_m.len()
                ),
            ));
        }
        for (k, &c) in cols.iter().enumerate() {
            if let Some(p) = msg.positions_m[c] {
                let p = Vector3::from(p);
                let o = *origin[k].get_or_insert(p);
                let d = p - o;
                acc[k].sum += d;
                acc[k].sum_sq += d.norm_squared();
                acc[k].n += 1;
            }
        }
    }
    let tol = session.table.max_residual_m;
    let mut means = BTreeMap::new();
    for (k, m) in wanted.iter().enumerate() {
        let a = &acc[k];
        if a.n == 0 {
            return Err(Error::input(
                &mocap_file,
                format!("marker {}", m.name),
                "never seen in this recording; expected it in at least one frame",
            ));
        }
        let mean_d = a.sum / a.n as f64;
        let spread = (a.sum_sq / a.n as f64 - mean_d.norm_squared()).max(0.0).sqrt();
        if spread > 2.0 * tol.max(0.001) {
            return Err(Error::input(
                &mocap_file,
                format!("marker {}", m.name),
                format!(
                    "moved during the recording (RMS spread {:.2} mm); board and base markers must stand still",
                    spread * 1e3
                ),
            ));
        }
        let mean = origin[k].expect("seen") + mean_d;
        means.insert(
            m.name.clone(),
            MarkerMean {
                mean_m: mean.into(),
                spread_m: spread,
                frames: a.n,
            },
        );
    }
    let reg_base = register(&mocap_file, "base", &session.markers.base, &means, tol)?;
    let mut registrations = Vec::new();
    let mut cavities = Vec::new();
    if let Some(board) = &board {
        let reg_board = register(&mocap_file, "board", &board.markers, &means, tol)?;
        let (rb, tb) = (reg_board.r(), reg_board.t());
        // Registration noise moves every cavity by about the RMS residual over sqrt(markers).
        let reg_sigma = |r: &Registration, n: usize| r.rms_residual_m / (n as f64).sqrt();
        let sigma = (board.cavity_sigma_m.powi(2)
            + reg_sigma(&reg_board, board.markers.len()).powi(2)
            + reg_sigma(&reg_base, session.markers.base.len()).powi(2))
        .sqrt();
        cavities = board
            .cavities
            .iter()
            .map(|c| {
                let v = rb * Vector3::from(c.position_m) + tb;
                BaseCavity {
                    id: c.id.clone(),
                    position_m: reg_base.inverse_apply(&v).into(),
                    sigma_m: sigma,
                }
            })
            .collect();
        registrations.push(reg_board);
    }
    registrations.push(reg_base);
    let mut prov = Provenance::new("dhcal-table");
    if let Some(b) = board_path {
        prov.input_file("board", b)?;
    }
    prov.input_file("mocap", mocap_path)?;
    prov.input_file("session", session_path)?;
    prov.parameters = if board.is_some() {
        serde_json::json!({ "max_residual_m": tol })
    } else {
        serde_json::json!({ "max_residual_m": tol, "base_only": true })
    };
    let doc = Cavities {
        schema: SCHEMA.to_string(),
        frame: "base".to_string(),
        board: board.as_ref().map(|b| b.name.clone()),
        registrations,
        markers: means,
        cavities,
        provenance: prov,
    };
    artefact::write_json_atomic(output, &doc)
}
