//! Forward kinematics of the measured point and its analytic Jacobian with respect to every
//! named parameter (link d, theta, a, alpha; base x, y, z, roll, pitch, yaw; tool x, y, z), for
//! standard and modified DH. The Jacobian columns follow from the screw geometry of each
//! elementary transform: a translation along a unit axis `u` moves the point by `u`; a rotation
//! about an axis `u` through `c` moves it by `u x (p - c)`. No I/O, no allocation per point
//! once a [`PointJacobian`] buffer exists. The same geometry gives the *joint* Jacobian that
//! inverse kinematics needs ([`Kinematics::joint_jacobian`]): a revolute joint turns the point
//! about its axis (`z_{i-1}` through `o_{i-1}` in DH, `z_i` through `o_i` in MDH), a prismatic
//! one slides it along that axis.

use nalgebra::{Matrix3, Matrix3xX, Matrix4, Vector3};

use crate::params::ParamId;
use crate::robot::{Convention, JointKind, Robot};

#[derive(Debug, Clone, Copy)]
struct LinkTerms {
    joint: JointKind,
    d: f64,
    theta: f64,
    a: f64,
    cos_alpha: f64,
    sin_alpha: f64,
    cos_theta: f64,
    sin_theta: f64,
}

/// A model prepared for fast evaluation. Build one per parameter vector (it is cheap).
#[derive(Debug, Clone)]
pub struct Kinematics {
    convention: Convention,
    links: Vec<LinkTerms>,
    base_t: Vector3<f64>,
    base_r: Matrix3<f64>,
    /// World axes of the base roll, pitch and yaw rotations (fixed per model).
    base_axes: [Vector3<f64>; 3],
    tool: Vector3<f64>,
    dof: usize,
    /// The non-geometric joint model: play and compliance per movable joint, and the masses
    /// gravity pulls on (empty when the model has none).
    joints: JointModel,
}

/// Backlash, compliance and masses of a model (see [`Kinematics::link_angles`]).
#[derive(Debug, Clone, Default)]
struct JointModel {
    /// Total play per movable joint, rad.
    backlash: Vec<f64>,
    /// Compliance per movable joint, rad/(N m).
    compliance: Vec<f64>,
    /// `(link, mass kg, centre of mass in the link's frame m)` of every link with a mass.
    masses: Vec<(usize, f64, Vector3<f64>)>,
}

/// Standard gravity, m/s^2, along -z of the robot's base frame (link 0's frame before the
/// base placement).
pub const GRAVITY: f64 = 9.81;

/// Position of the measured point and its Jacobian, one column per parameter of the full
/// parameter vector (see [`ParamId::index`]), in m per SI unit (m or rad).
#[derive(Debug, Clone)]
pub struct PointJacobian {
    /// Measured point in the measurement (base) frame, m.
    pub position: Vector3<f64>,
    /// `columns[ParamId::index(..)]` = d position / d parameter.
    pub columns: Vec<Vector3<f64>>,
    // Per-link axes and centres, kept between calls to avoid allocation.
    axes: Vec<[Vector3<f64>; 6]>,
}

impl PointJacobian {
    /// A buffer for a model with `n_links` links.
    pub fn new(n_links: usize) -> Self {
        PointJacobian {
            position: Vector3::zeros(),
            columns: vec![Vector3::zeros(); ParamId::geometric_count(n_links)],
            axes: vec![[Vector3::zeros(); 6]; n_links],
        }
    }
}

#[inline]
fn mul_rz(r: &mut Matrix3<f64>, c: f64, s: f64) {
    let c0 = r.column(0).into_owned();
    let c1 = r.column(1).into_owned();
    r.set_column(0, &(c0 * c + c1 * s));
    r.set_column(1, &(c1 * c - c0 * s));
}

#[inline]
fn mul_rx(r: &mut Matrix3<f64>, c: f64, s: f64) {
    let c1 = r.column(1).into_owned();
    let c2 = r.column(2).into_owned();
    r.set_column(1, &(c1 * c + c2 * s));
    r.set_column(2, &(c2 * c - c1 * s));
}

/// `[sin q, cos q]` of every joint value, for [`Kinematics::position_trig`].
pub fn joint_trig(q: &[f64]) -> Vec<[f64; 2]> {
    let mut out = vec![[0.0; 2]; q.len()];
    joint_trig_into(q, &mut out);
    out
}

/// [`joint_trig`] into `out` (as long as `q`).
pub fn joint_trig_into(q: &[f64], out: &mut [[f64; 2]]) {
    for (t, v) in out.iter_mut().zip(q) {
        let (s, c) = v.sin_cos();
        *t = [s, c];
    }
}

fn joint_model(robot: &Robot) -> JointModel {
    let movable = robot.links.iter().filter(|l| l.joint != JointKind::Fixed);
    let backlash: Vec<f64> = movable.clone().map(|l| l.backlash.unwrap_or(0.0)).collect();
    let compliance: Vec<f64> = movable.map(|l| l.compliance.unwrap_or(0.0)).collect();
    let none = |v: &[f64]| v.iter().all(|x| *x == 0.0);
    JointModel {
        backlash: if none(&backlash) { Vec::new() } else { backlash },
        compliance: if none(&compliance) { Vec::new() } else { compliance },
        masses: robot
            .links
            .iter()
            .enumerate()
            .filter_map(|(i, l)| match (l.mass, l.com) {
                (Some(m), Some(c)) if m > 0.0 => Some((i, m, c)),
                _ => None,
            })
            .collect(),
    }
}

/// World axes of the base's roll, pitch and yaw for R = Rz(yaw) Ry(pitch) Rx(roll):
/// dR/droll = [Rz Ry ex]x R, dR/dpitch = [Rz ey]x R, dR/dyaw = [ez]x R.
fn base_axes(rpy: &Vector3<f64>) -> [Vector3<f64>; 3] {
    let (sy, cy) = rpy[2].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    [
        Vector3::new(cy * cp, sy * cp, -sp),
        Vector3::new(-sy, cy, 0.0),
        Vector3::z(),
    ]
}

/// Points evaluated together by [`Kinematics::columns_lanes`].
pub const LANES: usize = 4;

/// One value per lane.
pub type Lane = [f64; LANES];

/// A 3-vector per lane, component-major: `v[axis][lane]`.
pub type Lane3 = [Lane; 3];

#[inline(always)]
fn lmap(f: impl Fn(usize) -> f64) -> Lane {
    let mut v = [0.0; LANES];
    for (l, x) in v.iter_mut().enumerate() {
        *x = f(l);
    }
    v
}

/// A [`Lane3`] from its elements `f(axis, lane)`.
#[inline(always)]
fn l3(f: impl Fn(usize, usize) -> f64) -> Lane3 {
    let mut v = [[0.0; LANES]; 3];
    for (a, row) in v.iter_mut().enumerate() {
        for (l, x) in row.iter_mut().enumerate() {
            *x = f(a, l);
        }
    }
    v
}

#[inline(always)]
fn l3_axpy(acc: &Lane3, v: &Lane3, s: &Lane) -> Lane3 {
    l3(|a, l| acc[a][l] + v[a][l] * s[l])
}

#[inline(always)]
fn l3_axpy_s(acc: &Lane3, v: &Lane3, s: f64) -> Lane3 {
    l3(|a, l| acc[a][l] + v[a][l] * s)
}

/// `u x (p - c)` per lane, in nalgebra's component order.
#[inline(always)]
fn l3_cross_from(u: &Lane3, p: &Lane3, c: &Lane3) -> Lane3 {
    let d = l3(|a, l| p[a][l] - c[a][l]);
    let (i, j) = ([1, 2, 0], [2, 0, 1]);
    l3(|a, l| u[i[a]][l] * d[j[a]][l] - u[j[a]][l] * d[i[a]][l])
}

/// Lane `ln` of `v` as a vector.
#[inline(always)]
pub fn lane(v: &Lane3, ln: usize) -> Vector3<f64> {
    Vector3::new(v[0][ln], v[1][ln], v[2][ln])
}

/// The joint values and `[sin, cos]` of the [`LANES`] points from point `j` of flat tables
/// (`dof` values per point) for the lane kernel, and how many of them are real: before `end`
/// fewer than [`LANES`] may remain, and then the last one fills the other lanes (through `pad`).
pub fn lane_inputs<'a>(
    joints: &'a [f64],
    trig: &'a [[f64; 2]],
    dof: usize,
    j: usize,
    end: usize,
    pad: &'a mut (Vec<f64>, Vec<[f64; 2]>),
) -> (&'a [f64], &'a [[f64; 2]], usize) {
    let used = (end - j).min(LANES);
    if used == LANES {
        let span = j * dof..(j + LANES) * dof;
        return (&joints[span.clone()], &trig[span], LANES);
    }
    pad.0.clear();
    pad.1.clear();
    for ln in 0..LANES {
        let k = j + ln.min(used - 1);
        pad.0.extend_from_slice(&joints[k * dof..(k + 1) * dof]);
        pad.1.extend_from_slice(&trig[k * dof..(k + 1) * dof]);
    }
    (&pad.0, &pad.1, used)
}

/// Scratch of [`Kinematics::columns_lanes`]: the per-link screw axes of four walks.
#[derive(Debug, Clone)]
pub struct LaneBuf {
    axes: Vec<[Lane3; 6]>,
}

impl LaneBuf {
    /// A buffer for a model with `n_links` links.
    pub fn new(n_links: usize) -> Self {
        LaneBuf {
            axes: vec![[[[0.0; LANES]; 3]; 6]; n_links],
        }
    }
}

impl Kinematics {
    /// The chain walk of [`LANES`] points, storing the per-link axes in `axes` when given.
    #[inline(always)]
    fn walk_lanes(
        &self,
        q: &[f64],
        trig: &[[f64; 2]],
        mut axes: Option<&mut [[Lane3; 6]]>,
    ) -> ([Lane3; 3], Lane3) {
        let dof = self.dof;
        assert!(
            q.len() == LANES * dof && trig.len() == LANES * dof,
            "LANES joint vectors"
        );
        let bc = |c: usize| -> Lane3 { l3(|a, _| self.base_r[(a, c)]) };
        let mut r: [Lane3; 3] = [bc(0), bc(1), bc(2)];
        let mut o: Lane3 = l3(|a, _| self.base_t[a]);
        let mut k = 0;
        for (i, l) in self.links.iter().enumerate() {
            let mut d = [l.d; LANES];
            let (s, c): (Lane, Lane) = match l.joint {
                JointKind::Revolute => {
                    let kk = k;
                    let t = |ln: usize| trig[ln * dof + kk];
                    k += 1;
                    (
                        lmap(|ln| l.sin_theta * t(ln)[1] + l.cos_theta * t(ln)[0]),
                        lmap(|ln| l.cos_theta * t(ln)[1] - l.sin_theta * t(ln)[0]),
                    )
                }
                JointKind::Prismatic => {
                    d = lmap(|ln| l.d + q[ln * dof + k]);
                    k += 1;
                    ([l.sin_theta; LANES], [l.cos_theta; LANES])
                }
                JointKind::Fixed => ([l.sin_theta; LANES], [l.cos_theta; LANES]),
            };
            // Rz(c, s) then Rx(cos alpha, sin alpha) on the columns, as mul_rz / mul_rx.
            let rz = |r: &mut [Lane3; 3]| {
                let (c0, c1) = (r[0], r[1]);
                r[0] = l3(|a, ln| c0[a][ln] * c[ln] + c1[a][ln] * s[ln]);
                r[1] = l3(|a, ln| c1[a][ln] * c[ln] - c0[a][ln] * s[ln]);
            };
            let (ca, sa) = (l.cos_alpha, l.sin_alpha);
            let rx = |r: &mut [Lane3; 3]| {
                let (c1, c2) = (r[1], r[2]);
                r[1] = l3(|a, ln| c1[a][ln] * ca + c2[a][ln] * sa);
                r[2] = l3(|a, ln| c2[a][ln] * ca - c1[a][ln] * sa);
            };
            match self.convention {
                Convention::Dh => {
                    let z_prev = r[2];
                    let o_prev = o;
                    o = l3_axpy(&o, &z_prev, &d);
                    rz(&mut r);
                    let x_i = r[0];
                    o = l3_axpy_s(&o, &x_i, l.a);
                    rx(&mut r);
                    if let Some(ax) = axes.as_deref_mut() {
                        ax[i] = [z_prev, z_prev, o_prev, x_i, x_i, o];
                    }
                }
                Convention::Mdh => {
                    let x_prev = r[0];
                    let o_prev = o;
                    rx(&mut r);
                    o = l3_axpy_s(&o, &x_prev, l.a);
                    rz(&mut r);
                    let z_i = r[2];
                    o = l3_axpy(&o, &z_i, &d);
                    if let Some(ax) = axes.as_deref_mut() {
                        ax[i] = [z_i, z_i, o, x_prev, x_prev, o_prev];
                    }
                }
            }
        }
        (r, o)
    }

    /// `o + R t`, in nalgebra's order: `((r0 t0 + r1 t1) + r2 t2)`, then added to `o`.
    #[inline(always)]
    fn tool_lanes(&self, r: &[Lane3; 3], o: &Lane3) -> Lane3 {
        let t = self.tool;
        let rt: Lane3 = l3(|a, ln| r[0][a][ln] * t[0] + r[1][a][ln] * t[1] + r[2][a][ln] * t[2]);
        l3(|a, ln| o[a][ln] + rt[a][ln])
    }

    /// [`Kinematics::position_trig`] for [`LANES`] points at once (same values, bit for bit).
    pub fn position_lanes(&self, q: &[f64], trig: &[[f64; 2]]) -> Lane3 {
        let (r, o) = self.walk_lanes(q, trig, None);
        self.tool_lanes(&r, &o)
    }

    /// [`Kinematics::columns_trig`] for [`LANES`] points at once, structure of arrays (every
    /// lane does exactly the scalar path's arithmetic, so the values are the same bit for bit;
    /// the lanes let the compiler use vector registers). `q` and `trig` hold the points' joint
    /// values and `[sin q, cos q]` one after the other (`LANES * dof` each); `out[k]` receives
    /// column `cols[k]` times `scale[k]`. Returns the measured points.
    pub fn columns_lanes(
        &self,
        q: &[f64],
        trig: &[[f64; 2]],
        cols: &[usize],
        scale: &[f64],
        buf: &mut LaneBuf,
        out: &mut [Lane3],
    ) -> Lane3 {
        let n = self.links.len();
        if buf.axes.len() != n {
            *buf = LaneBuf::new(n);
        }
        let (r, o) = self.walk_lanes(q, trig, Some(&mut buf.axes));
        let p = self.tool_lanes(&r, &o);
        for ((&c, &sc), slot) in cols.iter().zip(scale).zip(out.iter_mut()) {
            let v: Lane3 = if c < 4 * n {
                let ax = &buf.axes[c / 4];
                match c % 4 {
                    0 => ax[0],
                    1 => l3_cross_from(&ax[1], &p, &ax[2]),
                    2 => ax[3],
                    _ => l3_cross_from(&ax[4], &p, &ax[5]),
                }
            } else if c < 4 * n + 3 {
                let mut e = [[0.0; LANES]; 3];
                e[c - 4 * n] = [1.0; LANES];
                e
            } else if c < 4 * n + 6 {
                let u = self.base_axes[c - 4 * n - 3];
                let ul: Lane3 = l3(|a, _| u[a]);
                let bt: Lane3 = l3(|a, _| self.base_t[a]);
                l3_cross_from(&ul, &p, &bt)
            } else {
                r[c - 4 * n - 6]
            };
            *slot = l3(|a, ln| v[a][ln] * sc);
        }
        p
    }
}

impl Kinematics {
    /// Prepare `robot` for evaluation.
    pub fn new(robot: &Robot) -> Self {
        Kinematics {
            convention: robot.convention,
            links: robot
                .links
                .iter()
                .map(|l| LinkTerms {
                    joint: l.joint,
                    d: l.d,
                    theta: l.theta,
                    a: l.a,
                    cos_alpha: l.alpha.cos(),
                    sin_alpha: l.alpha.sin(),
                    cos_theta: l.theta.cos(),
                    sin_theta: l.theta.sin(),
                })
                .collect(),
            base_t: robot.base_xyz,
            base_r: robot.base_rotation(),
            base_axes: base_axes(&robot.base_rpy),
            tool: robot.tool,
            dof: robot.dof(),
            joints: joint_model(robot),
        }
    }

    /// Number of joint values a configuration has.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// Number of links.
    pub fn n_links(&self) -> usize {
        self.links.len()
    }

    /// Walk the chain; `visit(i, frame_before, origin_before, frame_after, origin_after, mid)`
    /// is not needed by callers, so the walk returns the final frame and stores per-link screw
    /// axes in `axes` when given.
    #[inline]
    fn walk(&self, q: &[f64], axes: Option<&mut [[Vector3<f64>; 6]]>) -> (Matrix3<f64>, Vector3<f64>) {
        self.walk_trig(q, None, axes)
    }

    /// The chain walk. With `trig` (`[sin q, cos q]` per joint value, precomputed once per
    /// configuration) a revolute joint's angle costs two multiply-adds instead of a `sin_cos`:
    /// `sin(theta + q) = sin theta cos q + cos theta sin q`.
    #[inline]
    fn walk_trig(
        &self,
        q: &[f64],
        trig: Option<&[[f64; 2]]>,
        mut axes: Option<&mut [[Vector3<f64>; 6]]>,
    ) -> (Matrix3<f64>, Vector3<f64>) {
        assert_eq!(
            q.len(),
            self.dof,
            "joint vector length must equal the number of movable links"
        );
        let mut r = self.base_r;
        let mut o = self.base_t;
        let mut k = 0;
        for (i, l) in self.links.iter().enumerate() {
            let mut d = l.d;
            let (s, c) = match l.joint {
                JointKind::Revolute => {
                    let sc = match trig {
                        Some(t) => {
                            let [sq, cq] = t[k];
                            (
                                l.sin_theta * cq + l.cos_theta * sq,
                                l.cos_theta * cq - l.sin_theta * sq,
                            )
                        }
                        None => (l.theta + q[k]).sin_cos(),
                    };
                    k += 1;
                    sc
                }
                JointKind::Prismatic => {
                    d += q[k];
                    k += 1;
                    (l.sin_theta, l.cos_theta)
                }
                JointKind::Fixed => (l.sin_theta, l.cos_theta),
            };
            match self.convention {
                Convention::Dh => {
                    let z_prev = r.column(2).into_owned();
                    let o_prev = o;
                    o += z_prev * d;
                    mul_rz(&mut r, c, s);
                    let x_i = r.column(0).into_owned();
                    o += x_i * l.a;
                    mul_rx(&mut r, l.cos_alpha, l.sin_alpha);
                    if let Some(ax) = axes.as_deref_mut() {
                        // d axis, theta axis, theta centre, a axis, alpha axis, alpha centre
                        ax[i] = [z_prev, z_prev, o_prev, x_i, x_i, o];
                    }
                }
                Convention::Mdh => {
                    let x_prev = r.column(0).into_owned();
                    let o_prev = o;
                    mul_rx(&mut r, l.cos_alpha, l.sin_alpha);
                    o += x_prev * l.a;
                    mul_rz(&mut r, c, s);
                    let z_i = r.column(2).into_owned();
                    o += z_i * d;
                    if let Some(ax) = axes.as_deref_mut() {
                        ax[i] = [z_i, z_i, o, x_prev, x_prev, o_prev];
                    }
                }
            }
        }
        (r, o)
    }

    /// The measured point for joint values `q` (rad for revolute, m for prismatic).
    pub fn position(&self, q: &[f64]) -> Vector3<f64> {
        let (r, o) = self.walk(q, None);
        o + r * self.tool
    }

    /// The 4x4 homogeneous transform of the last link frame with the tool offset applied.
    pub fn transform(&self, q: &[f64]) -> Matrix4<f64> {
        let (r, o) = self.walk(q, None);
        let p = o + r * self.tool;
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&p);
        m
    }

    /// Origins and rotations of every link frame (after each link), for model checks and URDF.
    pub fn frames(&self, q: &[f64]) -> Vec<(Matrix3<f64>, Vector3<f64>)> {
        let mut out = Vec::with_capacity(self.links.len());
        for n in 1..=self.links.len() {
            let part = Kinematics {
                links: self.links[..n].to_vec(),
                dof: self.links[..n]
                    .iter()
                    .filter(|l| l.joint != JointKind::Fixed)
                    .count(),
                ..self.clone()
            };
            out.push(part.walk(&q[..part.dof], None));
        }
        out
    }

    /// The measured point for `q` with its precomputed `[sin q, cos q]` (see [`joint_trig`]).
    pub fn position_trig(&self, q: &[f64], trig: &[[f64; 2]]) -> Vector3<f64> {
        let (r, o) = self.walk_trig(q, Some(trig), None);
        o + r * self.tool
    }

    /// The measured point and its full parameter Jacobian, into `out`.
    pub fn jacobian_into(&self, q: &[f64], out: &mut PointJacobian) {
        self.jacobian_into_trig(q, None, out)
    }

    /// [`Kinematics::jacobian_into`] with precomputed `[sin q, cos q]`.
    pub fn jacobian_into_trig(&self, q: &[f64], trig: Option<&[[f64; 2]]>, out: &mut PointJacobian) {
        let n = self.links.len();
        if out.axes.len() != n {
            *out = PointJacobian::new(n);
        }
        let (r, o) = self.walk_trig(q, trig, Some(&mut out.axes));
        let p = o + r * self.tool;
        out.position = p;
        for (c, slot) in out.columns.iter_mut().enumerate() {
            *slot = self.column(c, &p, &r, &out.axes);
        }
    }

    /// The measured point and only the Jacobian columns `cols` (indices as in
    /// [`ParamId::index`]), each times its `scale`, into `out`: what an identification needs
    /// per point, without the columns of parameters it does not solve for. `buf` holds the
    /// per-link axes between calls.
    pub fn columns_trig(
        &self,
        q: &[f64],
        trig: &[[f64; 2]],
        cols: &[usize],
        scale: &[f64],
        buf: &mut PointJacobian,
        out: &mut [Vector3<f64>],
    ) -> Vector3<f64> {
        let n = self.links.len();
        if buf.axes.len() != n {
            *buf = PointJacobian::new(n);
        }
        let (r, o) = self.walk_trig(q, Some(trig), Some(&mut buf.axes));
        let p = o + r * self.tool;
        buf.position = p;
        for ((&c, s), slot) in cols.iter().zip(scale).zip(out.iter_mut()) {
            *slot = self.column(c, &p, &r, &buf.axes) * *s;
        }
        p
    }

    /// Column `c` (see [`ParamId::index`]) of the parameter Jacobian at the point `p`, with `r`
    /// the last link's rotation and `axes` the per-link axes of the same walk.
    #[inline]
    fn column(
        &self,
        c: usize,
        p: &Vector3<f64>,
        r: &Matrix3<f64>,
        axes: &[[Vector3<f64>; 6]],
    ) -> Vector3<f64> {
        let n = self.links.len();
        if c < 4 * n {
            let [u_d, u_th, c_th, u_a, u_al, c_al] = axes[c / 4];
            match c % 4 {
                0 => u_d,
                1 => u_th.cross(&(p - c_th)),
                2 => u_a,
                _ => u_al.cross(&(p - c_al)),
            }
        } else if c < 4 * n + 3 {
            let mut e = Vector3::zeros();
            e[c - 4 * n] = 1.0;
            e
        } else if c < 4 * n + 6 {
            // R = Rz(yaw) Ry(pitch) Rx(roll): each rotation acts on p - t about its world axis.
            self.base_axes[c - 4 * n - 3].cross(&(p - self.base_t))
        } else {
            r.column(c - 4 * n - 6).into_owned()
        }
    }

    /// The measured point for joint values `q` and its joint Jacobian `d position / d q`, one
    /// column per movable link in link order (m/rad for revolute, m/m for prismatic joints).
    pub fn joint_jacobian(&self, q: &[f64]) -> (Vector3<f64>, Matrix3xX<f64>) {
        let mut axes = vec![[Vector3::zeros(); 6]; self.links.len()];
        let (r, o) = self.walk(q, Some(&mut axes));
        let p = o + r * self.tool;
        let mut jac = Matrix3xX::zeros(self.dof);
        let movable = self
            .links
            .iter()
            .zip(&axes)
            .filter(|(l, _)| l.joint != JointKind::Fixed);
        for (k, (l, ax)) in movable.enumerate() {
            let [u_d, u_th, c_th, ..] = *ax;
            let col = match l.joint {
                JointKind::Prismatic => u_d,
                _ => u_th.cross(&(p - c_th)),
            };
            jac.set_column(k, &col);
        }
        (p, jac)
    }
}

/// The non-geometric joint model: from the angles the encoders read to the angles the links
/// take. `q_link = q_b + compliance * tau(q_b)` with `q_b = q_encoder - s * backlash / 2`
/// (`s` the sign of the joint's last motion into the pose, 0 for none) and `tau` the static
/// gravity torque about each joint's axis. The torque is evaluated once, at the
/// backlash-corrected angles `q_b` (one fixed-point step: the torque's own change over a
/// deflection of a few mrad is second order, microns at the tool for the compliances dhcal
/// bounds).
impl Kinematics {
    /// Whether the model has any play or compliance (else link angles are encoder angles).
    pub fn has_joint_errors(&self) -> bool {
        !self.joints.backlash.is_empty() || !self.joints.compliance.is_empty()
    }

    /// Whether the model has any mass for gravity to act on.
    pub fn has_masses(&self) -> bool {
        !self.joints.masses.is_empty()
    }

    /// Static gravity torque about each movable joint's axis (N m; for a prismatic joint the
    /// force along it, N) at joint values `q`: every mass outboard of the joint, at its centre,
    /// pulled along -z of the robot's base frame with [`GRAVITY`].
    pub fn gravity_torques(&self, q: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.dof];
        self.gravity_torques_into(q, &mut out);
        out
    }

    /// [`Kinematics::gravity_torques`] into `out` (one value per movable joint).
    pub fn gravity_torques_into(&self, q: &[f64], out: &mut [f64]) {
        out.iter_mut().for_each(|t| *t = 0.0);
        if self.joints.masses.is_empty() {
            return;
        }
        let n = self.links.len();
        let mut axes = vec![[Vector3::zeros(); 6]; n];
        let (r_end, _) = self.walk(q, Some(&mut axes));
        // Gravity in the frame the chain is walked in (the base placement turns it).
        let g = self.base_r * Vector3::new(0.0, 0.0, -GRAVITY);
        // Each massive link's centre of mass and the force on it.
        let loads: Vec<(usize, Vector3<f64>, Vector3<f64>)> = self
            .joints
            .masses
            .iter()
            .map(|&(i, m, com)| {
                let (r, o) = self.link_frame(i, &axes, &r_end);
                (i, o + r * com, g * m)
            })
            .collect();
        let mut k = 0;
        for (i, l) in self.links.iter().enumerate() {
            if l.joint == JointKind::Fixed {
                continue;
            }
            let [u_d, u_th, c_th, ..] = axes[i];
            out[k] = loads
                .iter()
                .filter(|(m, ..)| *m >= i)
                .map(|(_, p, f)| match l.joint {
                    JointKind::Prismatic => f.dot(&u_d),
                    _ => (p - c_th).cross(f).dot(&u_th),
                })
                .sum();
            k += 1;
        }
    }

    /// Rotation and origin of link `i`'s own frame (after its transform) from the axes of a
    /// walk (`r_end` the walk's last rotation).
    fn link_frame(
        &self,
        i: usize,
        axes: &[[Vector3<f64>; 6]],
        r_end: &Matrix3<f64>,
    ) -> (Matrix3<f64>, Vector3<f64>) {
        let last = i + 1 == axes.len();
        let (x, z, o) = match self.convention {
            // DH: x_i is link i's a axis, z_i the next link's d axis, o_i where link i ends.
            Convention::Dh => (
                axes[i][3],
                if last {
                    r_end.column(2).into_owned()
                } else {
                    axes[i + 1][0]
                },
                axes[i][5],
            ),
            // MDH: z_i is link i's d axis through o_i, x_i the next link's a axis.
            Convention::Mdh => (
                if last {
                    r_end.column(0).into_owned()
                } else {
                    axes[i + 1][3]
                },
                axes[i][0],
                axes[i][2],
            ),
        };
        (Matrix3::from_columns(&[x, z.cross(&x), z]), o)
    }

    /// The link angles for encoder angles `q` and approach signs `approach` (one per movable
    /// joint, -1, 0 or +1; `None` as all 0) into `out`, and the gravity torques at the
    /// backlash-corrected angles into `tau` (zeros without masses).
    pub fn link_angles_into(&self, q: &[f64], approach: Option<&[i8]>, out: &mut [f64], tau: &mut [f64]) {
        out.copy_from_slice(q);
        if let (Some(s), false) = (approach, self.joints.backlash.is_empty()) {
            for ((v, b), s) in out.iter_mut().zip(&self.joints.backlash).zip(s) {
                *v -= f64::from(*s) * b * 0.5;
            }
        }
        if self.joints.compliance.is_empty() && self.joints.masses.is_empty() {
            tau.iter_mut().for_each(|t| *t = 0.0);
            return;
        }
        self.gravity_torques_into(out, tau);
        if !self.joints.compliance.is_empty() {
            for ((v, c), t) in out.iter_mut().zip(&self.joints.compliance).zip(tau.iter()) {
                *v += c * t;
            }
        }
    }

    /// [`Kinematics::link_angles_into`], allocating.
    pub fn link_angles(&self, q: &[f64], approach: Option<&[i8]>) -> Vec<f64> {
        let mut out = vec![0.0; q.len()];
        let mut tau = vec![0.0; q.len()];
        self.link_angles_into(q, approach, &mut out, &mut tau);
        out
    }

    /// The measured point for encoder angles `q` approached with `approach`: the position at
    /// the link angles (just [`Kinematics::position`] for a model without play or compliance).
    pub fn position_measured(&self, q: &[f64], approach: Option<&[i8]>) -> Vector3<f64> {
        if self.has_joint_errors() {
            self.position(&self.link_angles(q, approach))
        } else {
            self.position(q)
        }
    }
}
