//! Planar convex hulls and the distance of a point outside one: where a demanded centre
//! of pressure lies against a support polygon ([`crate::dynamics::validate`]).

/// A point of the plane.
pub type P2 = [f64; 2];

fn cross(o: P2, a: P2, b: P2) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// The convex hull of `points`, counter-clockwise, without collinear or repeated
/// vertices (Andrew's monotone chain). Fewer than three distinct points give those
/// points (a segment or a point); non-finite points are dropped.
pub fn convex_hull(points: &[P2]) -> Vec<P2> {
    let mut p: Vec<P2> = points
        .iter()
        .copied()
        .filter(|q| q.iter().all(|v| v.is_finite()))
        .collect();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let mut h: Vec<P2> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = h.len();
        let chain = |q: P2, h: &mut Vec<P2>| {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
                h.pop();
            }
            h.push(q);
        };
        if pass == 0 {
            p.iter().for_each(|&q| chain(q, &mut h));
        } else {
            p.iter().rev().for_each(|&q| chain(q, &mut h));
        }
        // The chain's last point starts the other chain.
        h.pop();
    }
    h
}

/// Distance from `x` to the segment `a`–`b`.
fn segment_distance(a: P2, b: P2, x: P2) -> f64 {
    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
    let l2 = ex * ex + ey * ey;
    let t = if l2 > 0.0 {
        (((x[0] - a[0]) * ex + (x[1] - a[1]) * ey) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a[0] + t * ex - x[0]).hypot(a[1] + t * ey - x[1])
}

/// How far `x` lies outside the convex polygon `hull` ([`convex_hull`]'s order): 0 on or
/// inside it, else the distance to its boundary. A hull of one or two points is a point
/// or a segment; an empty one is infinitely far.
pub fn distance_outside(hull: &[P2], x: P2) -> f64 {
    match hull.len() {
        0 => f64::INFINITY,
        1 => segment_distance(hull[0], hull[0], x),
        2 => segment_distance(hull[0], hull[1], x),
        n => {
            let edges = (0..n).map(|i| (hull[i], hull[(i + 1) % n]));
            if edges.clone().all(|(a, b)| cross(a, b, x) >= 0.0) {
                return 0.0;
            }
            edges
                .map(|(a, b)| segment_distance(a, b, x))
                .fold(f64::INFINITY, f64::min)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hull_of_a_grid_is_its_corners_counter_clockwise() {
        let mut pts = Vec::new();
        for i in 0..5 {
            for j in 0..4 {
                pts.push([i as f64 * 0.5, j as f64 / 3.0]);
            }
        }
        let h = convex_hull(&pts);
        assert_eq!(h, vec![[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]]);
        // A triangle keeps its order whatever the input's.
        let t = convex_hull(&[[1.0, 1.0], [0.0, 0.0], [2.0, 0.0], [1.0, 0.5]]);
        assert_eq!(t, vec![[0.0, 0.0], [2.0, 0.0], [1.0, 1.0]]);
    }

    #[test]
    fn distances_outside_a_square_are_euclidean() {
        let h = convex_hull(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]]);
        assert_eq!(distance_outside(&h, [0.5, 0.5]), 0.0);
        assert_eq!(distance_outside(&h, [1.0, 0.3]), 0.0, "on the boundary");
        assert!((distance_outside(&h, [1.25, 0.5]) - 0.25).abs() < 1e-15);
        assert!(
            (distance_outside(&h, [-0.3, 1.4]) - 0.5).abs() < 1e-15,
            "3-4-5 corner"
        );
        // Degenerate hulls: collinear points give their segment.
        let s = convex_hull(&[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]);
        assert_eq!(s.len(), 2);
        assert!((distance_outside(&s, [1.0, 0.2]) - 0.2).abs() < 1e-15);
        assert_eq!(distance_outside(&[], [0.0, 0.0]), f64::INFINITY);
    }
}
