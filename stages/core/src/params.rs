//! Parameter naming, shared by fit flags, bounds and reports: `<link>.d_m`, `<link>.theta_deg`,
//! `<link>.a_m`, `<link>.alpha_deg`, `base.{x,y,z}_m`, `base.{roll,pitch,yaw}_deg`,
//! `tool.{x,y,z}_m`, and the non-geometric joint parameters of revolute links
//! `<link>.backlash_deg` and `<link>.compliance_deg_per_nm`. Internally every parameter lives in
//! SI units (m, rad, rad/(N m)) at a fixed index of the full parameter vector: four per link in
//! link order, then six base, then three tool (the geometric parameters, whose Jacobian columns
//! [`crate::Kinematics`] forms), then one backlash and one compliance per link.

use crate::error::{Error, Result};
use crate::robot::Robot;

/// One of the four DH fields of a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ParamField {
    D,
    Theta,
    A,
    Alpha,
}

impl ParamField {
    /// All four, in index order.
    pub const ALL: [ParamField; 4] = [ParamField::D, ParamField::Theta, ParamField::A, ParamField::Alpha];

    /// Field name with unit, as in documents and flags.
    pub fn suffix(self) -> &'static str {
        match self {
            ParamField::D => "d_m",
            ParamField::Theta => "theta_deg",
            ParamField::A => "a_m",
            ParamField::Alpha => "alpha_deg",
        }
    }
}

const BASE_SUFFIX: [&str; 6] = ["x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg"];
const TOOL_SUFFIX: [&str; 3] = ["x_m", "y_m", "z_m"];

/// A geometric parameter of a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ParamId {
    /// A DH field of link `link` (index into `Robot::links`).
    Link { link: usize, field: ParamField },
    /// Base placement: 0..3 translation, 3..6 roll, pitch, yaw.
    Base(usize),
    /// Tool point: 0..3.
    Tool(usize),
    /// Total play of link `link`'s joint (rad).
    Backlash(usize),
    /// Compliance of link `link`'s joint (rad per N m of gravity torque).
    Compliance(usize),
}

/// What a parameter measures, which decides its default bound and display unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    /// A length, in m.
    Length,
    /// An angle, internally rad, displayed in deg.
    Angle,
    /// A joint compliance, internally rad/(N m), displayed in deg/(N m).
    Compliance,
}

impl ParamId {
    /// Number of parameters of a model with `n_links` links (geometric and joint parameters).
    pub fn count(n_links: usize) -> usize {
        6 * n_links + 9
    }

    /// Number of geometric parameters (the first ones of the full vector, whose Jacobian
    /// columns [`crate::Kinematics`] forms).
    pub fn geometric_count(n_links: usize) -> usize {
        4 * n_links + 9
    }

    /// Every parameter of `robot`, in index order: the geometric ones, then the backlash and
    /// compliance of every revolute link (the others have none).
    pub fn all(robot: &Robot) -> Vec<ParamId> {
        (0..Self::count(robot.links.len()))
            .map(|i| Self::from_index(i, robot.links.len()))
            .filter(|p| match p.joint_link() {
                Some(l) => robot.links[l].joint == crate::JointKind::Revolute,
                None => true,
            })
            .collect()
    }

    /// Every geometric parameter of `robot`, in index order.
    pub fn all_geometric(robot: &Robot) -> Vec<ParamId> {
        (0..Self::geometric_count(robot.links.len()))
            .map(|i| Self::from_index(i, robot.links.len()))
            .collect()
    }

    /// The link of a joint parameter (backlash or compliance); `None` for a geometric one.
    pub fn joint_link(self) -> Option<usize> {
        match self {
            ParamId::Backlash(l) | ParamId::Compliance(l) => Some(l),
            _ => None,
        }
    }

    /// Whether this is a geometric parameter (a DH field, base or tool).
    pub fn is_geometric(self) -> bool {
        self.joint_link().is_none()
    }

    /// Position in the full parameter vector.
    pub fn index(self, n_links: usize) -> usize {
        match self {
            ParamId::Link { link, field } => 4 * link + field as usize,
            ParamId::Base(k) => 4 * n_links + k,
            ParamId::Tool(k) => 4 * n_links + 6 + k,
            ParamId::Backlash(l) => 4 * n_links + 9 + l,
            ParamId::Compliance(l) => 5 * n_links + 9 + l,
        }
    }

    /// Inverse of [`ParamId::index`].
    pub fn from_index(i: usize, n_links: usize) -> Self {
        if i < 4 * n_links {
            ParamId::Link {
                link: i / 4,
                field: ParamField::ALL[i % 4],
            }
        } else if i < 4 * n_links + 6 {
            ParamId::Base(i - 4 * n_links)
        } else if i < 4 * n_links + 9 {
            ParamId::Tool(i - 4 * n_links - 6)
        } else if i < 5 * n_links + 9 {
            ParamId::Backlash(i - 4 * n_links - 9)
        } else {
            ParamId::Compliance(i - 5 * n_links - 9)
        }
    }

    /// Length, angle or compliance.
    pub fn kind(self) -> ParamKind {
        match self {
            ParamId::Link {
                field: ParamField::Theta | ParamField::Alpha,
                ..
            } => ParamKind::Angle,
            ParamId::Base(k) if k >= 3 => ParamKind::Angle,
            ParamId::Backlash(_) => ParamKind::Angle,
            ParamId::Compliance(_) => ParamKind::Compliance,
            _ => ParamKind::Length,
        }
    }

    /// Factor from the internal SI value to the named unit (deg for angles, m for lengths,
    /// deg/(N m) for compliances).
    pub fn display_scale(self) -> f64 {
        match self.kind() {
            ParamKind::Angle | ParamKind::Compliance => 180.0 / std::f64::consts::PI,
            ParamKind::Length => 1.0,
        }
    }

    /// An internal (SI) value in the named unit as dhcal writes it: metres as they are, an
    /// angle (or a compliance) in degrees by [`crate::robot::degrees_of`].
    pub fn display(self, si: f64) -> f64 {
        match self.kind() {
            ParamKind::Angle | ParamKind::Compliance => crate::robot::degrees_of(si),
            ParamKind::Length => si,
        }
    }

    /// The box a parameter with value `nominal` and bound `bound` may move in: `nominal +-
    /// bound`, except that a play or compliance cannot go below 0 (`[max(0, nominal - bound),
    /// nominal + bound]`).
    pub fn range(self, nominal: f64, bound: f64) -> [f64; 2] {
        match self {
            ParamId::Backlash(_) | ParamId::Compliance(_) => [(nominal - bound).max(0.0), nominal + bound],
            _ => [nominal - bound, nominal + bound],
        }
    }

    /// `value` (SI), moved towards `nominal` by as few units in the last place as it takes for
    /// its deviation to be within `bound` both in SI and as written (in the named unit,
    /// `display(value) - display(nominal)` against `display(bound)`), so that a bound holds
    /// exactly for whoever checks it in floating point from the artefacts: `0.076 - 0.005` is
    /// 0.071, yet `0.071 - 0.076` is -0.0050000000000000044.
    pub fn within_bound(self, nominal: f64, bound: f64, value: f64) -> f64 {
        let inside = |v: f64| {
            (v - nominal).abs() <= bound
                && (self.display(v) - self.display(nominal)).abs() <= self.display(bound)
        };
        // Well inside: nothing rounding can break.
        if !(value - nominal).abs().is_finite() || (value - nominal).abs() <= bound * (1.0 - 1e-9) {
            return value;
        }
        let mut v = value;
        for _ in 0..64 {
            if inside(v) {
                return v;
            }
            v = step_towards(v, nominal);
        }
        // (Unreachable for a finite bound: 64 steps are far more than rounding takes.)
        nominal + bound.copysign(value - nominal) * (1.0 - 1e-12)
    }

    /// The unit suffix of the name alone: `d_m`, `theta_deg`, `x_m`, `roll_deg`, ...
    pub fn suffix(self) -> &'static str {
        match self {
            ParamId::Link { field, .. } => field.suffix(),
            ParamId::Base(k) => BASE_SUFFIX[k],
            ParamId::Tool(k) => TOOL_SUFFIX[k],
            ParamId::Backlash(_) => "backlash_deg",
            ParamId::Compliance(_) => "compliance_deg_per_nm",
        }
    }

    /// Full name, e.g. `j2.d_m`, `base.yaw_deg`, `tool.x_m`.
    pub fn name(self, robot: &Robot) -> String {
        match self {
            ParamId::Link { link, field } => format!("{}.{}", robot.links[link].name, field.suffix()),
            ParamId::Base(k) => format!("base.{}", BASE_SUFFIX[k]),
            ParamId::Tool(k) => format!("tool.{}", TOOL_SUFFIX[k]),
            ParamId::Backlash(l) | ParamId::Compliance(l) => {
                format!("{}.{}", robot.links[l].name, self.suffix())
            }
        }
    }

    /// Parse a full parameter name for `robot`.
    pub fn parse(name: &str, robot: &Robot) -> Option<Self> {
        ParamId::all(robot).into_iter().find(|p| p.name(robot) == name)
    }

    /// Current value (SI) in `robot`.
    pub fn get(self, robot: &Robot) -> f64 {
        match self {
            ParamId::Link { link, field } => {
                let l = &robot.links[link];
                match field {
                    ParamField::D => l.d,
                    ParamField::Theta => l.theta,
                    ParamField::A => l.a,
                    ParamField::Alpha => l.alpha,
                }
            }
            ParamId::Base(k) if k < 3 => robot.base_xyz[k],
            ParamId::Base(k) => robot.base_rpy[k - 3],
            ParamId::Tool(k) => robot.tool[k],
            ParamId::Backlash(l) => robot.links[l].backlash.unwrap_or(0.0),
            ParamId::Compliance(l) => robot.links[l].compliance.unwrap_or(0.0),
        }
    }

    /// Set the value (SI) in `robot`.
    pub fn set(self, robot: &mut Robot, value: f64) {
        match self {
            ParamId::Link { link, field } => {
                let l = &mut robot.links[link];
                match field {
                    ParamField::D => l.d = value,
                    ParamField::Theta => l.theta = value,
                    ParamField::A => l.a = value,
                    ParamField::Alpha => l.alpha = value,
                }
            }
            ParamId::Base(k) if k < 3 => robot.base_xyz[k] = value,
            ParamId::Base(k) => robot.base_rpy[k - 3] = value,
            ParamId::Tool(k) => robot.tool[k] = value,
            ParamId::Backlash(l) => robot.links[l].backlash = Some(value),
            ParamId::Compliance(l) => robot.links[l].compliance = Some(value),
        }
    }
}

/// The next float from `v` towards `target` (`v` itself when they are equal).
fn step_towards(v: f64, target: f64) -> f64 {
    if v == target || !v.is_finite() {
        return v;
    }
    let bits = v.to_bits();
    let up = (target > v) == (v > 0.0 || (v == 0.0 && target > 0.0));
    if v == 0.0 {
        let tiny = f64::from_bits(1);
        return if target > 0.0 { tiny } else { -tiny };
    }
    f64::from_bits(if up { bits + 1 } else { bits - 1 })
}

/// `*` matches any run of characters, `?` one character; everything else literally.
pub fn glob_match(pattern: &str, text: &str) -> bool {
    fn go(p: &[u8], t: &[u8]) -> bool {
        match (p.first(), t.first()) {
            (None, None) => true,
            (Some(b'*'), _) => go(&p[1..], t) || (!t.is_empty() && go(p, &t[1..])),
            (Some(b'?'), Some(_)) => go(&p[1..], &t[1..]),
            (Some(a), Some(b)) if a == b => go(&p[1..], &t[1..]),
            _ => false,
        }
    }
    go(pattern.as_bytes(), text.as_bytes())
}

/// Every parameter of `robot` whose name matches `pattern` (a name or a glob). A joint
/// parameter (play, compliance) is matched only by a pattern that names its kind
/// (`'*.backlash_deg'`, `j2.compliance*`): `*` and `j1.*` mean the geometric parameters, as they
/// always did. An empty match is a usage error naming the pattern, so a typo never silently
/// frees or fixes nothing.
pub fn select(pattern: &str, robot: &Robot) -> Result<Vec<ParamId>> {
    let names_kind = |p: &ParamId| match p {
        ParamId::Backlash(_) => pattern.contains("backlash"),
        ParamId::Compliance(_) => pattern.contains("compliance"),
        _ => true,
    };
    let hits: Vec<ParamId> = ParamId::all(robot)
        .into_iter()
        .filter(|p| names_kind(p) && glob_match(pattern, &p.name(robot)))
        .collect();
    if hits.is_empty() {
        let names: Vec<String> = ParamId::all(robot).iter().map(|p| p.name(robot)).collect();
        return Err(Error::usage(format!(
            "parameter pattern {pattern:?} matches no parameter of model {:?}; parameters are: {}",
            robot.name,
            names.join(", ")
        )));
    }
    Ok(hits)
}

// ---- The fit's free set and bounds, shared by dhcal-fit and dhcal-model check. ----

/// Default bound for a parameter, in SI units, from its suffix.
pub fn default_bound(p: ParamId) -> f64 {
    match p.suffix() {
        "d_m" | "a_m" => 0.005,
        "theta_deg" | "alpha_deg" => 2f64.to_radians(),
        "x_m" | "y_m" | "z_m" => 0.05,
        // Play from 0 to 1 deg: gear trains of small arms have arc-minutes to half a degree
        // (the demo's 3-8 mrad); 1 deg also holds worn spur gears, and more is a broken arm.
        "backlash_deg" => 1f64.to_radians(),
        // Up to 0.1 deg per N m (1.7 mrad/(N m)): a humanoid's or a light arm's joints deflect
        // 0.01-0.05 deg per N m; at 20 N m the bound is a 2 deg sag, far beyond a stiff arm.
        "compliance_deg_per_nm" => 0.1f64.to_radians(),
        _ => 5f64.to_radians(),
    }
}

/// The paper's Table 3 set: d, a, alpha of every link, theta of every moving link.
pub fn default_free(robot: &Robot) -> Vec<ParamId> {
    ParamId::all(robot)
        .into_iter()
        .filter(|p| match *p {
            ParamId::Link { link, field } => {
                field != ParamField::Theta || robot.links[link].joint != crate::JointKind::Fixed
            }
            _ => false,
        })
        .collect()
}

fn is_glob(s: &str) -> bool {
    s.contains(['*', '?'])
}

/// Resolve the free set: the default set, plus every parameter a `free` pattern matches, minus
/// every one a `fix` pattern matches, with this precedence where both match: `--free` beats a
/// glob in `--fix` (`--fix '*' --free 'base.*'` fits the base pose alone), and an exact name in
/// `--fix` beats a glob in `--free` (`--free 'base.*' --fix base.z_m`). The same exact name in
/// both is refused as a contradiction. Returned in parameter-index order.
pub fn resolve_free(robot: &Robot, free: &[String], fix: &[String]) -> Result<Vec<ParamId>> {
    let mut set: Vec<ParamId> = default_free(robot);
    let mut freed = Vec::new();
    let mut exact_free = Vec::new();
    for pat in free {
        for p in select(pat, robot)? {
            freed.push(p);
            if !is_glob(pat) {
                exact_free.push(p);
            }
            if !set.contains(&p) {
                set.push(p);
            }
        }
    }
    for pat in fix {
        let hits = select(pat, robot)?;
        if !is_glob(pat) {
            if let Some(p) = hits.iter().find(|p| exact_free.contains(p)) {
                return Err(Error::usage(format!(
                    "{} is named both by --free and by --fix: say which",
                    p.name(robot)
                )));
            }
        }
        set.retain(|p| !hits.contains(p) || (is_glob(pat) && freed.contains(p)));
    }
    set.sort_by_key(|p| p.index(robot.links.len()));
    Ok(set)
}

/// Parse `--bound KEY=VALUE` flags into SI bounds per free parameter. `KEY` is a field suffix
/// (`d_m`, `theta_deg`, `x_m`, ...; applies to every parameter with that suffix) or a parameter
/// name or glob (`j1.d_m`, `base.*`); values are in the key's unit (deg for `_deg`). Suffix
/// keys apply first, then names, each in the order given.
pub fn resolve_bounds(robot: &Robot, params: &[ParamId], flags: &[String]) -> Result<Vec<f64>> {
    let mut bounds: Vec<f64> = params.iter().map(|&p| default_bound(p)).collect();
    let mut parsed = Vec::new();
    for f in flags {
        let (key, value) = f
            .split_once('=')
            .ok_or_else(|| Error::usage(format!("--bound {f:?}: expected KEY=VALUE, e.g. d_m=0.005")))?;
        let v: f64 = value
            .trim()
            .parse()
            .map_err(|_| Error::usage(format!("--bound {f:?}: {value:?} is not a number")))?;
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::usage(format!(
                "--bound {f:?}: a bound must be a positive number (fix a parameter with --fix instead)"
            )));
        }
        parsed.push((key.trim().to_string(), v));
    }
    let all = ParamId::all(robot);
    let suffixes: Vec<&str> = all.iter().map(|p| p.suffix()).collect();
    for (key, v) in parsed.iter().filter(|(k, _)| !k.contains('.')) {
        if !suffixes.contains(&key.as_str()) {
            return Err(Error::usage(format!(
                "--bound {key}={v}: {key:?} is neither a field (d_m, theta_deg, a_m, alpha_deg, x_m, \
                 y_m, z_m, roll_deg, pitch_deg, yaw_deg, backlash_deg, compliance_deg_per_nm) nor a \
                 parameter name"
            )));
        }
        for (b, p) in bounds.iter_mut().zip(params) {
            if p.suffix() == key {
                *b = v / p.display_scale();
            }
        }
    }
    for (key, v) in parsed.iter().filter(|(k, _)| k.contains('.')) {
        let hits = select(key, robot)?;
        for (b, p) in bounds.iter_mut().zip(params) {
            if hits.contains(p) {
                *b = v / p.display_scale();
            }
        }
    }
    Ok(bounds)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm() -> Robot {
        let doc: crate::robot::RobotDoc = serde_json::from_str(
            r#"{"schema": "dhcal.robot/1", "name": "t", "convention": "dh", "links": [
                {"name": "j1", "joint": "revolute", "d_m": 0.1, "theta_deg": 0, "a_m": 0, "alpha_deg": 90},
                {"name": "j2", "joint": "revolute", "d_m": 0, "theta_deg": 0, "a_m": 0.4, "alpha_deg": 0}]}"#,
        )
        .expect("a document");
        Robot::from_doc(doc, "t.json").expect("a model")
    }

    fn names(robot: &Robot, free: &[&str], fix: &[&str]) -> Vec<String> {
        let s = |v: &[&str]| v.iter().map(|p| p.to_string()).collect::<Vec<_>>();
        resolve_free(robot, &s(free), &s(fix))
            .expect("resolved")
            .iter()
            .map(|p| p.name(robot))
            .collect()
    }

    #[test]
    fn free_beats_a_fix_glob_and_an_exact_fix_beats_a_free_glob() {
        let r = arm();
        assert_eq!(
            names(&r, &["base.*"], &["*"]),
            [
                "base.x_m",
                "base.y_m",
                "base.z_m",
                "base.roll_deg",
                "base.pitch_deg",
                "base.yaw_deg"
            ]
        );
        assert_eq!(names(&r, &["j2.a_m"], &["*"]), ["j2.a_m"]);
        assert_eq!(
            names(&r, &["tool.*"], &["tool.z_m", "j*"]),
            ["tool.x_m", "tool.y_m"]
        );
        assert!(names(&r, &[], &["*"]).is_empty());
        // The same exact name both ways is a contradiction.
        let both = resolve_free(&r, &["j1.d_m".into()], &["j1.d_m".into()]).unwrap_err();
        assert!(both.to_string().contains("j1.d_m is named both"), "{both}");
    }

    #[test]
    fn joint_parameters_are_named_by_their_kind_only() {
        let r = arm();
        assert_eq!(
            names(&r, &["j1.*"], &["*"]),
            ["j1.d_m", "j1.theta_deg", "j1.a_m", "j1.alpha_deg"]
        );
        assert_eq!(
            names(&r, &["*.backlash_deg"], &["*"]),
            ["j1.backlash_deg", "j2.backlash_deg"]
        );
        assert_eq!(
            names(&r, &["j2.compliance*"], &["*"]),
            ["j2.compliance_deg_per_nm"]
        );
        assert_eq!(
            names(&r, &["j2.backlash_deg"], &[]).last().map(String::as_str),
            Some("j2.backlash_deg")
        );
    }

    #[test]
    fn globs() {
        assert!(glob_match("j1.*", "j1.d_m"));
        assert!(glob_match("*.d_m", "tool.d_m"));
        assert!(!glob_match("j1.*", "j11.d_m"));
        assert!(glob_match("j?.a_m", "j3.a_m"));
        assert!(!glob_match("j?.a_m", "j3.d_m"));
    }

    #[test]
    fn degrees_read_back_as_written() {
        // to_degrees alone turns 30 degrees into 29.999999999999996.
        assert_ne!(30f64.to_radians().to_degrees(), 30.0);
        for d in [30.0, 90.0, -90.0, 0.0, 2.0, 0.1, 89.4740, -1.025, 179.999, 1e-7] {
            assert_eq!(crate::robot::degrees_of(f64::to_radians(d)), d, "{d}");
        }
        // Any angle: back as the same radians whenever to_degrees' value reads back so (not
        // every float of radians is some float of degrees times pi / 180), else within an ulp.
        let mut v = 0.123_f64;
        for _ in 0..1000 {
            v = (v * 7.77).rem_euclid(6.3) - 3.15;
            let back = crate::robot::degrees_of(v).to_radians();
            if v.to_degrees().to_radians() == v {
                assert_eq!(back, v, "{v}");
            }
            assert!((back - v).abs() <= f64::EPSILON * v.abs(), "{v}");
        }
    }

    #[test]
    fn a_value_on_its_bound_is_within_it_as_written() {
        let d = ParamId::Link {
            link: 0,
            field: ParamField::D,
        };
        // 0.076 - 0.005 = 0.071, but 0.071 - 0.076 = -0.0050000000000000044.
        assert!((0.076f64 - 0.005 - 0.076).abs() > 0.005);
        let v = d.within_bound(0.076, 0.005, 0.076 - 0.005);
        assert!((v - 0.076).abs() <= 0.005);
        assert!(
            (0.076 - 0.005 - v).abs() <= 2.0 * f64::EPSILON * 0.076,
            "moved by one ulp or two only"
        );
        // Inside the bound: unchanged, to the bit.
        assert_eq!(d.within_bound(0.076, 0.005, 0.0731), 0.0731);
        let alpha = ParamId::Link {
            link: 0,
            field: ParamField::Alpha,
        };
        for (nominal_deg, sign) in [
            (90.0f64, -1.0),
            (90.0, 1.0),
            (-90.0, 1.0),
            (0.0, -1.0),
            (30.0, 1.0),
        ] {
            let (n, b) = (nominal_deg.to_radians(), 2f64.to_radians());
            let v = alpha.within_bound(n, b, n + sign * b);
            assert!((v - n).abs() <= b);
            assert!((alpha.display(v) - alpha.display(n)).abs() <= alpha.display(b));
            assert_eq!(alpha.display(b), 2.0);
        }
    }
}
