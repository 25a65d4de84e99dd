//! Small vector helpers. Positions and velocities are stored as `[f64; 3]`.

/// A 3-vector of `f64`.
pub type Vec3 = [f64; 3];

/// Squared Euclidean distance between `a` and `b`.
#[inline(always)]
pub fn distance2(a: &Vec3, b: &Vec3) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    dx * dx + dy * dy + dz * dz
}

/// The dot product a·b = a₀b₀ + a₁b₁ + a₂b₂, summed in that order.
#[inline(always)]
pub fn dot(a: &Vec3, b: &Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The squared length |a|² (= `dot(a, a)`).
#[inline(always)]
pub fn norm2(a: &Vec3) -> f64 {
    dot(a, a)
}

/// The length |a|.
#[inline(always)]
pub fn norm(a: &Vec3) -> f64 {
    norm2(a).sqrt()
}

/// The difference a − b.
#[inline(always)]
pub fn sub(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// The cross product a × b.
#[inline(always)]
pub fn cross(a: &Vec3, b: &Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Axis-aligned bounding box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub lo: Vec3,
    /// Upper corner.
    pub hi: Vec3,
}

impl Aabb {
    /// The empty box (grows to fit the first point added).
    pub const EMPTY: Aabb = Aabb {
        lo: [f64::INFINITY; 3],
        hi: [f64::NEG_INFINITY; 3],
    };

    /// Grows the box to contain `p`.
    #[inline]
    pub fn grow(&mut self, p: &Vec3) {
        for k in 0..3 {
            self.lo[k] = self.lo[k].min(p[k]);
            self.hi[k] = self.hi[k].max(p[k]);
        }
    }

    /// Smallest box holding both.
    #[inline]
    pub fn union(&self, o: &Aabb) -> Aabb {
        let mut b = *self;
        for k in 0..3 {
            b.lo[k] = b.lo[k].min(o.lo[k]);
            b.hi[k] = b.hi[k].max(o.hi[k]);
        }
        b
    }

    /// Squared distance from point `p` to the box (0 inside).
    #[inline(always)]
    pub fn distance2_to_point(&self, p: &Vec3) -> f64 {
        let mut d2 = 0.0;
        for k in 0..3 {
            let d = (self.lo[k] - p[k]).max(0.0).max(p[k] - self.hi[k]);
            d2 += d * d;
        }
        d2
    }

    /// Squared distance between two boxes (0 if they overlap).
    #[inline(always)]
    pub fn distance2_to_box(&self, o: &Aabb) -> f64 {
        let mut d2 = 0.0;
        for k in 0..3 {
            let d = (self.lo[k] - o.hi[k]).max(0.0).max(o.lo[k] - self.hi[k]);
            d2 += d * d;
        }
        d2
    }

    /// True when the closed boxes share a point (false if either is empty).
    #[inline(always)]
    pub fn intersects(&self, o: &Aabb) -> bool {
        (0..3).all(|k| self.lo[k] <= o.hi[k] && o.lo[k] <= self.hi[k])
    }

    /// Edge lengths.
    pub fn extent(&self) -> Vec3 {
        [
            self.hi[0] - self.lo[0],
            self.hi[1] - self.lo[1],
            self.hi[2] - self.lo[2],
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_helpers_agree_with_their_definitions() {
        let a = [1.5, -2.25, 0.75];
        let b = [-0.5, 4.0, 3.125];
        // Written out in the same order, so the bits agree exactly.
        assert_eq!(dot(&a, &b), a[0] * b[0] + a[1] * b[1] + a[2] * b[2]);
        assert_eq!(norm2(&a), a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
        assert_eq!(norm(&a), norm2(&a).sqrt());
        assert_eq!(distance2(&a, &b), norm2(&sub(&a, &b)));
        // a × b is perpendicular to both, and |a × b|² = |a|²|b|² − (a·b)² (Lagrange's identity).
        let c = cross(&a, &b);
        let scale = norm2(&a) * norm2(&b);
        assert!(dot(&c, &a).abs() < 1e-14 * scale);
        assert!(dot(&c, &b).abs() < 1e-14 * scale);
        assert!((norm2(&c) - (scale - dot(&a, &b).powi(2))).abs() < 1e-13 * scale);
        assert_eq!(cross(&[1.0, 0.0, 0.0], &[0.0, 1.0, 0.0]), [0.0, 0.0, 1.0]);
    }
}
