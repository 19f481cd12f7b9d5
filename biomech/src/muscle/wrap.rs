//! Pure wrapping geometry, independent of the model: one tendon segment between two
//! points `x0`, `x1` passing a sphere or an (infinite) cylinder, with MuJoCo's rules
//! for when the wrap is active and which way round it goes (see the parent module's
//! docs for the equations). Everything here is in metres; poses are world-from-geom.

use nalgebra::{Isometry3, Point3, Vector2, Vector3};
use std::f64::consts::PI;

/// Values below this count as zero (MuJoCo's `mjMINVAL`).
const MINVAL: f64 = 1e-15;

/// Shape of a wrapping geom. Cylinders are infinite along their local z axis, as in
/// MuJoCo (the geom's half-height does not limit the wrap).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WrapShape {
    /// Sphere of this radius about the geom origin.
    Sphere { radius: f64 },
    /// Cylinder of this radius about the geom's local z axis.
    Cylinder { radius: f64 },
}

impl WrapShape {
    /// The radius of the sphere or of the cylinder's cross-section.
    pub fn radius(&self) -> f64 {
        match *self {
            WrapShape::Sphere { radius } | WrapShape::Cylinder { radius } => radius,
        }
    }
}

/// An active wrap: the path runs `x0 → t0`, along the surface `t0 → t1` (length
/// `arc_length`), then `t1 → x1`. Tangent points are in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wrap {
    /// Where the path leaves the straight segment from `x0` and touches the geom.
    pub t0: Point3<f64>,
    /// Where the path leaves the geom towards `x1`.
    pub t1: Point3<f64>,
    /// Length of the path on the surface between `t0` and `t1` (zero for the
    /// side-site-inside case, where `t0 == t1`).
    pub arc_length: f64,
}

impl Wrap {
    /// Total length `|x0 t0| + arc + |t1 x1|` of the wrapped segment.
    pub fn total_length(&self, x0: &Point3<f64>, x1: &Point3<f64>) -> f64 {
        (self.t0 - x0).norm() + self.arc_length + (x1 - self.t1).norm()
    }
}

/// Wrap the segment `x0 → x1` around a geom at `pose` (world from geom), with an
/// optional side site (world position). Returns `None` when MuJoCo would not wrap
/// (straight segment), otherwise the tangent points and the surface length.
pub fn wrap(
    x0: &Point3<f64>,
    x1: &Point3<f64>,
    pose: &Isometry3<f64>,
    shape: WrapShape,
    side: Option<&Point3<f64>>,
) -> Option<Wrap> {
    let radius = shape.radius();
    let p0 = pose.inverse_transform_point(x0).coords;
    let p1 = pose.inverse_transform_point(x1).coords;
    if p0.norm() < MINVAL || p1.norm() < MINVAL {
        return None;
    }

    // In-plane frame (e0, e1): for a sphere the plane through the centre and both
    // points; for a cylinder the cross-section (local x, y).
    let (e0, e1) = match shape {
        WrapShape::Sphere { .. } => {
            let e0 = p0.normalize();
            let mut normal = p0.cross(&p1);
            if normal.norm() < MINVAL {
                // Points collinear with the centre: any plane containing them.
                let i = e0.iamax();
                let mut helper = Vector3::new(1.0, 1.0, 1.0);
                helper[i] = 0.0;
                normal = e0.cross(&helper);
            }
            let normal = normal.normalize();
            (e0, normal.cross(&e0).normalize())
        }
        WrapShape::Cylinder { .. } => (Vector3::x(), Vector3::y()),
    };
    let project = |v: &Vector3<f64>| Vector2::new(v.dot(&e0), v.dot(&e1));
    let a = project(&p0);
    let b = project(&p1);

    let side_local = side.map(|s| pose.inverse_transform_point(s).coords);
    let (pnt0, pnt1, arc2d) = match side_local {
        Some(s) if s.norm() < radius => {
            let t = wrap_inside(&a, &b, radius)?;
            (t, t, 0.0)
        }
        _ => {
            let sd = side_local.map(|s| {
                let v = project(&s);
                let n = v.norm();
                if n < MINVAL {
                    Vector2::new(radius, 0.0)
                } else {
                    v * (radius / n)
                }
            });
            wrap_circle(&a, &b, sd.as_ref(), radius)?
        }
    };

    let mut r0 = e0 * pnt0.x + e1 * pnt0.y;
    let mut r1 = e0 * pnt1.x + e1 * pnt1.y;
    let mut arc_length = arc2d;
    if let WrapShape::Cylinder { .. } = shape {
        // Helix: heights interpolated in proportion to the in-plane path length.
        let l0 = (Vector2::new(p0.x, p0.y) - pnt0).norm();
        let l1 = (Vector2::new(p1.x, p1.y) - pnt1).norm();
        let total = l0 + arc2d + l1;
        let dz = p1.z - p0.z;
        r0.z = p0.z + dz * l0 / total;
        r1.z = p0.z + dz * (l0 + arc2d) / total;
        let h = r1.z - r0.z;
        arc_length = (arc2d * arc2d + h * h).sqrt();
    }
    Some(Wrap {
        t0: pose * Point3::from(r0),
        t1: pose * Point3::from(r1),
        arc_length,
    })
}

/// Whether the closed 2-D segments `p1 p2` and `p3 p4` intersect (parallel ones never do).
fn segments_intersect(
    p1: &Vector2<f64>,
    p2: &Vector2<f64>,
    p3: &Vector2<f64>,
    p4: &Vector2<f64>,
) -> bool {
    let d12 = p2 - p1;
    let d34 = p4 - p3;
    let det = d34.y * d12.x - d34.x * d12.y;
    if det.abs() < MINVAL {
        return false;
    }
    let w = p1 - p3;
    let s = (d34.x * w.y - d34.y * w.x) / det;
    let u = (d12.x * w.y - d12.y * w.x) / det;
    (0.0..=1.0).contains(&s) && (0.0..=1.0).contains(&u)
}

/// 2-D wrap of `a → b` around the circle of `radius` at the origin. `side` (already
/// scaled to the radius) picks the side. Returns the two tangent points and the arc
/// length, or `None` for no wrap.
fn wrap_circle(
    a: &Vector2<f64>,
    b: &Vector2<f64>,
    side: Option<&Vector2<f64>>,
    radius: f64,
) -> Option<(Vector2<f64>, Vector2<f64>, f64)> {
    let rr = radius * radius;
    let aa = a.norm_squared();
    let bb = b.norm_squared();
    if aa < rr || bb < rr || radius < MINVAL {
        return None;
    }
    let d = b - a;
    let dd = d.norm_squared();
    if dd < MINVAL {
        return None;
    }
    // Closest point of the segment to the centre; if it is outside the circle, wrap
    // only when a side site lies on the opposite side (it then forces the wrap).
    let s = (-d.dot(a) / dd).clamp(0.0, 1.0);
    let closest = a + d * s;
    if closest.norm_squared() > rr && side.is_none_or(|sd| sd.dot(&closest) >= 0.0) {
        return None;
    }

    // Tangent points from a and from b; candidate k = 0 goes clockwise round the
    // centre (a's tangent rotated towards -90°), k = 1 anticlockwise.
    let ra = (aa - rr).sqrt();
    let rb = (bb - rr).sqrt();
    let perp_cw = |v: &Vector2<f64>| Vector2::new(v.y, -v.x);
    let candidate = |sgn: f64| {
        let t0 = (a * rr + perp_cw(a) * (sgn * radius * ra)) / aa;
        let t1 = (b * rr - perp_cw(b) * (sgn * radius * rb)) / bb;
        (t0, t1)
    };
    let cands = [candidate(1.0), candidate(-1.0)];
    let goodness = |(t0, t1): &(Vector2<f64>, Vector2<f64>)| {
        if segments_intersect(a, t0, b, t1) {
            return -10000.0;
        }
        match side {
            Some(sd) => {
                let mid = t0 + t1;
                let n = mid.norm();
                let mid = if n < MINVAL {
                    Vector2::new(1.0, 0.0)
                } else {
                    mid / n
                };
                mid.dot(sd)
            }
            None => -(t0 - t1).norm_squared(),
        }
    };
    let k = if goodness(&cands[0]) > goodness(&cands[1]) {
        0
    } else {
        1
    };
    let (t0, t1) = cands[k];
    if segments_intersect(a, &t0, b, &t1) {
        return None;
    }
    // Angle swept from t0 to t1 in the candidate's direction, in [0, 2π).
    let ccw = (t0.x * t1.y - t0.y * t1.x).atan2(t0.dot(&t1));
    let swept = if k == 0 { -ccw } else { ccw };
    let swept = if swept < 0.0 { swept + 2.0 * PI } else { swept };
    Some((t0, t1, radius * swept))
}

/// 2-D "inside" wrap (side site inside the geom): the single point `t` on the circle
/// where the broken line `a → t → b` is stationary (equal angles with the radius).
/// Returns `None` when MuJoCo would not wrap; on numerical failure MuJoCo keeps a
/// fallback point (the normalised mid-point), and so do we.
fn wrap_inside(a: &Vector2<f64>, b: &Vector2<f64>, radius: f64) -> Option<Vector2<f64>> {
    const MAXITER: usize = 20;
    const ZINIT: f64 = 1.0 - 1e-7;
    const TOL: f64 = 1e-6;

    let len0 = a.norm();
    let len1 = b.norm();
    let d = b - a;
    let dd = d.norm_squared();
    if len0 <= radius || len1 <= radius || radius < MINVAL || len0 < MINVAL || len1 < MINVAL {
        return None;
    }
    if dd > MINVAL {
        let s = -d.dot(a) / dd;
        if s > 0.0 && s < 1.0 && (a + d * s).norm() <= radius {
            return None;
        }
    }
    let mid = (a + b) * 0.5;
    let fallback = if mid.norm() < MINVAL {
        Vector2::new(radius, 0.0)
    } else {
        mid * (radius / mid.norm())
    };

    // With z = sin of the angle at t, the angles at the centre add up to the angle G
    // between a and b: asin(Az) + asin(Bz) - 2 asin(z) + G = 0, A = r/|a|, B = r/|b|.
    let aa = radius / len0;
    let bb = radius / len1;
    let cos_g = (len0 * len0 + len1 * len1 - dd) / (2.0 * len0 * len1);
    if cos_g < -1.0 + MINVAL {
        return None;
    }
    if cos_g > 1.0 - MINVAL {
        return Some(fallback);
    }
    let g = cos_g.acos();
    let f_of = |z: f64| (aa * z).asin() + (bb * z).asin() - 2.0 * z.asin() + g;
    let mut z = ZINIT;
    let mut f = f_of(z);
    if f > 0.0 {
        return Some(fallback);
    }
    let mut iter = 0;
    while iter < MAXITER && f.abs() > TOL {
        let df = aa / (1.0 - z * z * aa * aa).sqrt().max(MINVAL)
            + bb / (1.0 - z * z * bb * bb).sqrt().max(MINVAL)
            - 2.0 / (1.0 - z * z).sqrt().max(MINVAL);
        if df > -MINVAL {
            return Some(fallback);
        }
        let z1 = z - f / df;
        if z1 > z {
            return Some(fallback);
        }
        z = z1;
        f = f_of(z);
        if f > TOL {
            return Some(fallback);
        }
        iter += 1;
    }
    if iter >= MAXITER {
        return Some(fallback);
    }
    // Rotate from the end point that is clockwise of the other, by its centre angle.
    let (v, ang) = if a.x * b.y - a.y * b.x > 0.0 {
        (a / len0, z.asin() - (aa * z).asin())
    } else {
        (b / len1, z.asin() - (bb * z).asin())
    };
    let (s, c) = ang.sin_cos();
    Some(Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y) * radius)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn approx(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    /// Analytic geodesic between two points outside a circle/sphere of radius r at
    /// distances d0, d1 whose directions make angle `gamma` at the centre, going the
    /// short way: tangents sqrt(d²-r²) each, arc r(γ - acos(r/d0) - acos(r/d1)).
    fn geodesic(d0: f64, d1: f64, gamma: f64, r: f64) -> f64 {
        let arc = gamma - (r / d0).acos() - (r / d1).acos();
        (d0 * d0 - r * r).sqrt() + (d1 * d1 - r * r).sqrt() + r * arc
    }

    #[test]
    fn sphere_wrap_matches_tangent_arc_tangent() {
        let r = 0.05;
        let pose = Isometry3::from_parts(
            Translation3::new(0.1, -0.2, 0.3),
            UnitQuaternion::from_euler_angles(0.3, -0.7, 1.1),
        );
        // Points at distances 0.12 and 0.09, 150° apart, in a tilted plane.
        let (d0, d1, gamma) = (0.12, 0.09, 150f64.to_radians());
        let u = Vector3::new(1.0, 2.0, -0.5).normalize();
        let w = u.cross(&Vector3::new(0.3, -1.0, 0.2)).normalize();
        let v = w.cross(&u);
        let l0 = u * d0;
        let l1 = (u * gamma.cos() + v * gamma.sin()) * d1;
        let x0 = pose * Point3::from(l0);
        let x1 = pose * Point3::from(l1);
        let got = wrap(&x0, &x1, &pose, WrapShape::Sphere { radius: r }, None).expect("wraps");
        let expect = geodesic(d0, d1, gamma, r);
        assert!(
            approx(got.total_length(&x0, &x1), expect, 1e-12),
            "{} vs {}",
            got.total_length(&x0, &x1),
            expect
        );
        // Tangent points on the sphere, and the segments are tangent there.
        for (t, x) in [(got.t0, x0), (got.t1, x1)] {
            let tl = pose.inverse_transform_point(&t).coords;
            assert!(approx(tl.norm(), r, 1e-12));
            let xl = pose.inverse_transform_point(&x).coords;
            assert!(tl.dot(&(xl - tl)).abs() < 1e-12, "segment not tangent");
        }
        // Arc length equals r × angle between tangent points.
        let a0 = pose.inverse_transform_point(&got.t0).coords;
        let a1 = pose.inverse_transform_point(&got.t1).coords;
        assert!(approx(got.arc_length, r * a0.angle(&a1), 1e-12));
    }

    #[test]
    fn no_wrap_when_line_misses_and_no_side() {
        let pose = Isometry3::identity();
        let x0 = Point3::new(-0.1, 0.06, 0.0);
        let x1 = Point3::new(0.1, 0.06, 0.02);
        for shape in [
            WrapShape::Sphere { radius: 0.05 },
            WrapShape::Cylinder { radius: 0.05 },
        ] {
            assert!(wrap(&x0, &x1, &pose, shape, None).is_none());
            // A side site on the same side as the line does not force a wrap either.
            let side = Point3::new(0.0, 0.2, 0.0);
            assert!(wrap(&x0, &x1, &pose, shape, Some(&side)).is_none());
        }
        // Same line, radius larger than the miss distance: wraps.
        assert!(wrap(&x0, &x1, &pose, WrapShape::Cylinder { radius: 0.061 }, None).is_some());
    }

    #[test]
    fn no_wrap_when_an_end_is_inside() {
        let pose = Isometry3::identity();
        let x0 = Point3::new(0.01, 0.0, 0.0);
        let x1 = Point3::new(0.0, -0.2, 0.0);
        assert!(wrap(&x0, &x1, &pose, WrapShape::Cylinder { radius: 0.05 }, None).is_none());
    }

    #[test]
    fn side_site_chooses_the_side() {
        // Line through the centre of a unit-ish circle: both ways are equally long;
        // the side site picks y>0 or y<0, and the tangent points follow it.
        let pose = Isometry3::identity();
        let r = 0.03;
        let x0 = Point3::new(-0.1, 0.0, 0.0);
        let x1 = Point3::new(0.1, 0.0, 0.0);
        let shape = WrapShape::Cylinder { radius: r };
        let up = wrap(&x0, &x1, &pose, shape, Some(&Point3::new(0.0, 0.1, 0.0))).unwrap();
        let down = wrap(&x0, &x1, &pose, shape, Some(&Point3::new(0.0, -0.1, 0.0))).unwrap();
        assert!(up.t0.y > 0.0 && up.t1.y > 0.0);
        assert!(down.t0.y < 0.0 && down.t1.y < 0.0);
        let expect = geodesic(0.1, 0.1, PI, r);
        assert!(approx(up.total_length(&x0, &x1), expect, 1e-12));
        assert!(approx(down.total_length(&x0, &x1), expect, 1e-12));

        // Line passes at y = +0.02 (inside the circle): no side → short way (over the
        // top); side site below → forced the long way round underneath.
        let x0 = Point3::new(-0.1, 0.02, 0.0);
        let x1 = Point3::new(0.1, 0.02, 0.0);
        let short = wrap(&x0, &x1, &pose, shape, None).unwrap();
        let long = wrap(&x0, &x1, &pose, shape, Some(&Point3::new(0.0, -0.1, 0.0))).unwrap();
        assert!(short.t0.y > 0.0 && long.t0.y < 0.0);
        assert!(long.total_length(&x0, &x1) > short.total_length(&x0, &x1) + 0.01);

        // Line misses above (y = 0.04 > r) but the side site is below: MuJoCo forces
        // the wrap round the bottom.
        let x0 = Point3::new(-0.1, 0.04, 0.0);
        let x1 = Point3::new(0.1, 0.04, 0.0);
        let forced = wrap(&x0, &x1, &pose, shape, Some(&Point3::new(0.0, -0.1, 0.0))).unwrap();
        assert!(forced.t0.y < 0.0 && forced.t1.y < 0.0);
        let d = (0.1f64 * 0.1 + 0.04 * 0.04).sqrt();
        // Angle at the centre between the two ends, measured round the bottom.
        let gamma = 2.0 * PI - 2.0 * (0.1f64).atan2(0.04);
        assert!(approx(
            forced.total_length(&x0, &x1),
            geodesic(d, d, gamma, r),
            1e-12
        ));
    }

    #[test]
    fn cylinder_helix_is_unrolled_straight_line() {
        // On the developed (unrolled) cylinder plus its tangent planes, the path is a
        // straight line: total length = sqrt(L2d² + Δz²) with L2d the in-plane
        // geodesic, and the slope dz/ds is the same on all three pieces.
        let r = 0.025;
        let pose = Isometry3::from_parts(
            Translation3::new(0.0, -0.4, 0.0),
            UnitQuaternion::from_euler_angles(0.2, 0.1, -0.3),
        );
        let (d0, d1, gamma): (f64, f64, f64) = (0.06, 0.045, 2.5);
        let l0 = Vector3::new(d0, 0.0, -0.05);
        let l1 = Vector3::new(d1 * gamma.cos(), d1 * gamma.sin(), 0.07);
        let x0 = pose * Point3::from(l0);
        let x1 = pose * Point3::from(l1);
        let w = wrap(&x0, &x1, &pose, WrapShape::Cylinder { radius: r }, None).unwrap();
        let l2d = geodesic(d0, d1, gamma, r);
        let dz: f64 = 0.12;
        let expect = (l2d * l2d + dz * dz).sqrt();
        assert!(
            approx(w.total_length(&x0, &x1), expect, 1e-12),
            "{} vs {}",
            w.total_length(&x0, &x1),
            expect
        );
        let t0 = pose.inverse_transform_point(&w.t0).coords;
        let t1 = pose.inverse_transform_point(&w.t1).coords;
        assert!(approx(t0.xy().norm(), r, 1e-12) && approx(t1.xy().norm(), r, 1e-12));
        let slope = dz / l2d;
        let s0 = (t0.z - l0.z) / (t0.xy() - l0.xy()).norm();
        let s1 = (l1.z - t1.z) / (l1.xy() - t1.xy()).norm();
        let sa = (t1.z - t0.z) / (r * t0.xy().angle(&t1.xy()));
        for s in [s0, s1, sa] {
            assert!(approx(s, slope, 1e-10), "slope {s} vs {slope}");
        }
    }

    #[test]
    fn segment_intersection() {
        let v = Vector2::new;
        assert!(segments_intersect(
            &v(0.0, 0.0),
            &v(1.0, 1.0),
            &v(0.0, 1.0),
            &v(1.0, 0.0)
        ));
        assert!(!segments_intersect(
            &v(0.0, 0.0),
            &v(1.0, 1.0),
            &v(2.0, 0.0),
            &v(3.0, 1.0)
        ));
        assert!(!segments_intersect(
            &v(0.0, 0.0),
            &v(1.0, 0.0),
            &v(0.0, 1.0),
            &v(1.0, 1.0)
        ));
    }

    #[test]
    fn inside_wrap_is_stationary_point_on_circle() {
        // Side site inside: the path touches the circle at one point where the angles
        // with the radius are equal (reflection), and only if the line misses it.
        let pose = Isometry3::identity();
        let r = 0.03;
        let shape = WrapShape::Cylinder { radius: r };
        let side = Point3::new(0.0, 0.0, 0.0);
        let x0 = Point3::new(-0.08, 0.05, 0.0);
        let x1 = Point3::new(0.06, 0.07, 0.0);
        let w = wrap(&x0, &x1, &pose, shape, Some(&side)).expect("inside wrap");
        assert_eq!(w.arc_length, 0.0);
        assert!((w.t0 - w.t1).norm() < 1e-15);
        let t = w.t0.coords;
        assert!(approx(t.xy().norm(), r, 1e-12));
        let n = t.normalize();
        let c0 = (x0.coords - t).normalize().dot(&n);
        let c1 = (x1.coords - t).normalize().dot(&n);
        assert!(approx(c0, c1, 1e-5), "reflection angles {c0} vs {c1}");
        // Stationary: moving t along the circle does not shorten the path.
        let len = |phi: f64| {
            let p = Vector3::new(r * phi.cos(), r * phi.sin(), 0.0);
            (x0.coords - p).norm() + (x1.coords - p).norm()
        };
        let phi = t.y.atan2(t.x);
        let l = len(phi);
        assert!(len(phi + 1e-3) > l - 1e-9 && len(phi - 1e-3) > l - 1e-9);
        // Line through the circle: no wrap.
        let x1 = Point3::new(0.08, -0.01, 0.0);
        assert!(wrap(&x0, &x1, &pose, shape, Some(&side)).is_none());
    }
}
