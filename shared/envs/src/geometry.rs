//! 2D collision geometry for point agents among capsule walls.
//!
//! The original benchmarks ran a MuJoCo point mass whose frictionless contacts (`condim=1`) let it
//! slide along walls, and whose capsule walls have round ends that funnel it into doors.
//! [`slide_move`] reproduces that kinematically: it sub-steps the motion and projects the agent
//! out of every wall along the contact normal, which cancels only the normal part of the motion.
//! Everything here works on `[f32; 2]` and allocates nothing.

/// A 2D point or vector.
pub type Vec2 = [f32; 2];

/// The longest sub-step [`slide_move`] takes. Together with the half-clearance bound it keeps every
/// sub-step well below the distance at which the agent could cross a wall's centre line.
pub const MAX_SUBSTEP: f32 = 0.02;

/// Penetration below this is accepted, so that a point pushed to exactly the clearance distance is
/// not pushed again because of rounding.
const CONTACT_SLOP: f32 = 1e-6;

/// Contacts resolved per sub-step (one per pass); two walls meeting at a right angle need two.
const MAX_PUSH_PASSES: usize = 6;

#[inline]
fn sub(a: Vec2, b: Vec2) -> Vec2 {
    [a[0] - b[0], a[1] - b[1]]
}

#[inline]
fn dot(a: Vec2, b: Vec2) -> f32 {
    a[0] * b[0] + a[1] * b[1]
}

/// Euclidean distance between two points.
#[inline]
pub fn distance(a: Vec2, b: Vec2) -> f32 {
    let d = sub(a, b);
    dot(d, d).sqrt()
}

/// The point of segment `a`-`b` closest to `p` (`a` when the segment is degenerate).
pub fn closest_point_on_segment(a: Vec2, b: Vec2, p: Vec2) -> Vec2 {
    let ab = sub(b, a);
    let len_sq = dot(ab, ab);
    if len_sq <= 0.0 {
        return a;
    }
    let t = (dot(sub(p, a), ab) / len_sq).clamp(0.0, 1.0);
    [a[0] + t * ab[0], a[1] + t * ab[1]]
}

/// An axis-aligned rectangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: Vec2,
    pub max: Vec2,
}

impl Aabb {
    /// The square `[-half, half]^2`.
    pub fn centered_square(half: f32) -> Self {
        Aabb {
            min: [-half, -half],
            max: [half, half],
        }
    }

    /// The rectangle shrunk by `margin` on every side (may become empty; see [`Aabb::clamp`]).
    pub fn shrunk(&self, margin: f32) -> Self {
        Aabb {
            min: [self.min[0] + margin, self.min[1] + margin],
            max: [self.max[0] - margin, self.max[1] - margin],
        }
    }

    pub fn contains(&self, p: Vec2) -> bool {
        p[0] >= self.min[0] && p[0] <= self.max[0] && p[1] >= self.min[1] && p[1] <= self.max[1]
    }

    /// The nearest point of the rectangle (its centre line when it is empty along an axis).
    #[inline]
    pub fn clamp(&self, p: Vec2) -> Vec2 {
        let axis = |v: f32, lo: f32, hi: f32| {
            if lo > hi {
                0.5 * (lo + hi)
            } else {
                v.clamp(lo, hi)
            }
        };
        [
            axis(p[0], self.min[0], self.max[0]),
            axis(p[1], self.min[1], self.max[1]),
        ]
    }

    #[inline]
    fn overlaps(&self, other: &Aabb) -> bool {
        self.min[0] <= other.max[0]
            && other.min[0] <= self.max[0]
            && self.min[1] <= other.max[1]
            && other.min[1] <= self.max[1]
    }
}

/// A wall: the points within `radius` of the segment `a`-`b` (MuJoCo's capsule geom seen from
/// above). Derived quantities are cached so that collision tests need no division.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capsule {
    a: Vec2,
    b: Vec2,
    radius: f32,
    ab: Vec2,
    /// `1 / |ab|^2`, or 0 for a degenerate segment (then the capsule is a disc around `a`).
    inv_len_sq: f32,
    /// Bounding box of the centre segment (not inflated by the radius).
    seg_box: Aabb,
}

impl Capsule {
    pub fn new(a: Vec2, b: Vec2, radius: f32) -> Self {
        let ab = sub(b, a);
        let len_sq = dot(ab, ab);
        Capsule {
            a,
            b,
            radius,
            ab,
            inv_len_sq: if len_sq > 0.0 { 1.0 / len_sq } else { 0.0 },
            seg_box: Aabb {
                min: [a[0].min(b[0]), a[1].min(b[1])],
                max: [a[0].max(b[0]), a[1].max(b[1])],
            },
        }
    }

    /// A capsule from a config segment `[x0, y0, x1, y1]`.
    pub fn from_segment(segment: [f32; 4], radius: f32) -> Self {
        Capsule::new([segment[0], segment[1]], [segment[2], segment[3]], radius)
    }

    pub fn a(&self) -> Vec2 {
        self.a
    }
    pub fn b(&self) -> Vec2 {
        self.b
    }
    pub fn radius(&self) -> f32 {
        self.radius
    }

    /// The point of the centre segment closest to `p`.
    #[inline]
    pub fn closest_point(&self, p: Vec2) -> Vec2 {
        let t = (dot(sub(p, self.a), self.ab) * self.inv_len_sq).clamp(0.0, 1.0);
        [self.a[0] + t * self.ab[0], self.a[1] + t * self.ab[1]]
    }

    /// Distance from `p` to the centre segment.
    pub fn distance_to_segment(&self, p: Vec2) -> f32 {
        distance(p, self.closest_point(p))
    }

    /// Signed distance from the capsule's surface to `p`: negative inside the wall.
    pub fn distance_to_point(&self, p: Vec2) -> f32 {
        self.distance_to_segment(p) - self.radius
    }

    /// The capsule's bounding box grown by `margin`.
    fn inflated_box(&self, margin: f32) -> Aabb {
        self.seg_box.shrunk(-(self.radius + margin))
    }

    /// When `p` is closer than `clearance` to the centre segment: how much closer, and the
    /// segment's closest point.
    #[inline]
    fn contact(&self, p: Vec2, clearance: f32) -> Option<(f32, Vec2)> {
        let reach = clearance - CONTACT_SLOP;
        let bx = &self.seg_box;
        if p[0] < bx.min[0] - reach
            || p[0] > bx.max[0] + reach
            || p[1] < bx.min[1] - reach
            || p[1] > bx.max[1] + reach
        {
            return None;
        }
        let q = self.closest_point(p);
        let d = sub(p, q);
        let d_sq = dot(d, d);
        (d_sq < reach * reach).then(|| (clearance - d_sq.sqrt(), q))
    }

    /// `p` moved to exactly `clearance` from `q` (its closest segment point) along the contact
    /// normal. `from` (where the agent came from) picks the side when `p` lies on the segment.
    #[inline]
    fn push_out(&self, p: Vec2, q: Vec2, clearance: f32, from: Vec2) -> Vec2 {
        let d = sub(p, q);
        let d_sq = dot(d, d);
        let normal = if d_sq > 1e-20 {
            let inv = 1.0 / d_sq.sqrt();
            [d[0] * inv, d[1] * inv]
        } else {
            self.fallback_normal(q, from)
        };
        [q[0] + normal[0] * clearance, q[1] + normal[1] * clearance]
    }

    /// A unit normal for a point sitting on the centre segment: towards where it came from, else
    /// the segment's left-hand perpendicular, else +x.
    #[cold]
    fn fallback_normal(&self, q: Vec2, from: Vec2) -> Vec2 {
        let back = sub(from, q);
        let back_sq = dot(back, back);
        if back_sq > 1e-20 {
            let inv = 1.0 / back_sq.sqrt();
            return [back[0] * inv, back[1] * inv];
        }
        let len_sq = dot(self.ab, self.ab);
        if len_sq > 0.0 {
            let inv = 1.0 / len_sq.sqrt();
            return [-self.ab[1] * inv, self.ab[0] * inv];
        }
        [1.0, 0.0]
    }
}

/// Moves a disc of `agent_radius` centred at `pos` by `delta` among `walls`, inside `bounds` (the
/// region the whole disc must stay in), and returns the new centre.
///
/// The motion is cut into sub-steps no longer than [`MAX_SUBSTEP`] nor half the smallest
/// wall-plus-agent clearance, so the agent can never tunnel through a wall; after each sub-step it
/// is pushed out of any wall it entered, to exactly the clearance distance, along the contact
/// normal. Pushing along the normal keeps the tangential part of the motion: the agent slides
/// along flat walls and around round wall ends (into doors) instead of stopping. A start inside a
/// wall is pushed out as well, even for a zero `delta`.
///
/// Walls whose bounding box is far from the motion are skipped up front; with none near, the move
/// is a single clamp.
pub fn slide_move(
    pos: Vec2,
    delta: Vec2,
    walls: &[Capsule],
    agent_radius: f32,
    bounds: Aabb,
) -> Vec2 {
    let inner = bounds.shrunk(agent_radius);
    let len = dot(delta, delta).sqrt();

    // Everything the agent can reach this call: the swept box of the motion, grown by the agent's
    // radius and by a generous bound on how far push-outs can carry it sideways (each sub-step's
    // push-out is at most that sub-step's length, a little more in a corner).
    let reach = agent_radius + 3.0 * len + 1e-3;
    let swept = Aabb {
        min: [
            pos[0].min(pos[0] + delta[0]) - reach,
            pos[1].min(pos[1] + delta[1]) - reach,
        ],
        max: [
            pos[0].max(pos[0] + delta[0]) + reach,
            pos[1].max(pos[1] + delta[1]) + reach,
        ],
    };

    // Bit i set: wall i may be touched. Walls past the 64th are always checked.
    let mut near: u64 = 0;
    let mut min_clearance = f32::INFINITY;
    for (i, wall) in walls.iter().enumerate() {
        if i >= 64 || wall.inflated_box(0.0).overlaps(&swept) {
            if i < 64 {
                near |= 1 << i;
            }
            min_clearance = min_clearance.min(wall.radius + agent_radius);
        }
    }
    if min_clearance == f32::INFINITY {
        return inner.clamp([pos[0] + delta[0], pos[1] + delta[1]]);
    }

    let max_step = MAX_SUBSTEP.min(0.5 * min_clearance).max(1e-5);
    let substeps = ((len / max_step).ceil() as usize).max(1);
    let step = [delta[0] / substeps as f32, delta[1] / substeps as f32];

    let mut p = pos;
    for _ in 0..substeps {
        let from = p;
        p = inner.clamp([p[0] + step[0], p[1] + step[1]]);
        // Resolve the deepest contact first, then look again: where walls overlap (a round end
        // lying on another wall) the shallower contact is usually gone by then, whereas pushing
        // out of it first would shove the agent sideways along the wall.
        for _ in 0..MAX_PUSH_PASSES {
            let mut deepest: Option<(f32, Vec2, usize)> = None;
            for (i, wall) in walls.iter().enumerate() {
                if i < 64 && near & (1 << i) == 0 {
                    continue;
                }
                if let Some((depth, q)) = wall.contact(p, wall.radius + agent_radius) {
                    if deepest.is_none_or(|(d, _, _)| depth > d) {
                        deepest = Some((depth, q, i));
                    }
                }
            }
            let Some((_, q, i)) = deepest else { break };
            p = inner.clamp(walls[i].push_out(p, q, walls[i].radius + agent_radius, from));
        }
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPS: f32 = 1e-5;

    fn close(a: Vec2, b: Vec2) -> bool {
        distance(a, b) < EPS
    }

    #[test]
    fn the_closest_point_is_clamped_to_the_segment_ends() {
        let c = Capsule::new([0.0, 0.0], [1.0, 0.0], 0.1);
        assert!(close(c.closest_point([0.5, 2.0]), [0.5, 0.0]));
        assert!(close(c.closest_point([-3.0, 1.0]), [0.0, 0.0]));
        assert!(close(c.closest_point([4.0, -1.0]), [1.0, 0.0]));
        assert!(close(
            closest_point_on_segment([0.0, 0.0], [0.0, 1.0], [0.3, 0.4]),
            [0.0, 0.4]
        ));
        // A degenerate segment is a disc around its point.
        assert!(close(
            closest_point_on_segment([1.0, 1.0], [1.0, 1.0], [5.0, 5.0]),
            [1.0, 1.0]
        ));
        assert!(close(
            Capsule::new([1.0, 1.0], [1.0, 1.0], 0.1).closest_point([3.0, 1.0]),
            [1.0, 1.0]
        ));
    }

    #[test]
    fn the_distance_to_a_capsule_is_signed_and_measured_from_its_surface() {
        let c = Capsule::new([0.0, 0.0], [1.0, 0.0], 0.1);
        assert!((c.distance_to_point([0.5, 0.5]) - 0.4).abs() < EPS);
        assert!((c.distance_to_point([0.5, 0.05]) + 0.05).abs() < EPS);
        assert!((c.distance_to_point([1.3, 0.4]) - 0.4).abs() < EPS);
        assert!((c.distance_to_segment([1.3, 0.4]) - 0.5).abs() < EPS);
    }

    #[test]
    fn a_free_move_is_exact_and_the_border_clamps_it() {
        let bounds = Aabb::centered_square(1.0);
        let walls = [Capsule::new([0.5, -1.0], [0.5, 1.0], 0.03)];
        assert_eq!(
            slide_move([-0.5, 0.0], [0.1, 0.2], &walls, 0.01, bounds),
            [-0.4, 0.2]
        );
        let p = slide_move([-0.95, 0.95], [-0.2, 0.2], &walls, 0.01, bounds);
        assert!(close(p, [-0.99, 0.99]), "{p:?}");
        // Clamping to the border keeps the tangential motion too.
        let p = slide_move([-0.95, 0.0], [-0.2, 0.1], &walls, 0.01, bounds);
        assert!(close(p, [-0.99, 0.1]), "{p:?}");
    }

    #[test]
    fn a_long_move_cannot_tunnel_through_a_thin_wall() {
        let bounds = Aabb::centered_square(1.0);
        let walls = [Capsule::new([0.0, -1.0], [0.0, 1.0], 0.002)];
        for &agent_radius in &[0.0, 0.001, 0.01] {
            let p = slide_move([-0.3, 0.1], [0.9, 0.05], &walls, agent_radius, bounds);
            let clearance = 0.002 + agent_radius;
            assert!((p[0] + clearance).abs() < EPS, "r={agent_radius}: {p:?}");
            assert!(
                (p[1] - 0.15).abs() < EPS,
                "the vertical motion is kept: {p:?}"
            );
        }
    }

    #[test]
    fn a_point_inside_a_wall_is_pushed_out_to_the_clearance() {
        let bounds = Aabb::centered_square(1.0);
        let walls = [Capsule::new([0.0, 0.0], [0.5, 0.0], 0.03)];
        let p = slide_move([0.2, 0.01], [0.0, 0.0], &walls, 0.01, bounds);
        assert!(close(p, [0.2, 0.04]), "{p:?}");
        // Exactly on the centre line: out on the side it came from.
        let p = slide_move([0.2, -0.03], [0.0, 0.03], &walls, 0.0, bounds);
        assert!(
            p[1] <= -0.03 + EPS && walls[0].distance_to_point(p) > -EPS,
            "{p:?}"
        );
    }

    #[test]
    fn a_round_end_deflects_the_agent_around_it() {
        let bounds = Aabb::centered_square(1.0);
        // Wall end at the origin; the agent passes 0.02 above its axis moving -x.
        let walls = [Capsule::new([0.0, -1.0], [0.0, 0.0], 0.03)];
        let p = slide_move([0.2, 0.02], [-0.4, 0.0], &walls, 0.01, bounds);
        assert!(p[0] < -0.15 && p[1] > 0.02, "went around the end: {p:?}");
        assert!(walls[0].distance_to_segment(p) >= 0.04 - 1e-4);
    }

    #[test]
    fn two_walls_meeting_at_a_right_angle_hold_the_agent_in_the_corner() {
        let bounds = Aabb::centered_square(1.0);
        let walls = [
            Capsule::new([0.0, 0.0], [0.6, 0.0], 0.03),
            Capsule::new([0.0, -0.6], [0.0, 0.0], 0.03),
        ];
        let mut p = [0.2, -0.3];
        for _ in 0..20 {
            p = slide_move(p, [-0.05, 0.05], &walls, 0.01, bounds);
        }
        assert!(close(p, [0.04, -0.04]), "{p:?}");
    }
}
