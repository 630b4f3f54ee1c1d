//! Vehicle footprints and their overlap: the project's own collision check, every step.
//!
//! A footprint is the vehicle's rectangle (length x width) around its centre, turned by its
//! heading. Overlap uses the separating-axis test on the two rectangles' four edge normals.
//! Coordinates may be world or Frenet (s, y): along the nearly straight corridor both give the
//! same answer to well under a centimetre.

/// A vehicle rectangle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// Centre (m).
    pub x: f64,
    pub y: f64,
    /// Heading (rad, counter-clockwise from the x axis).
    pub heading: f64,
    pub length_m: f64,
    pub width_m: f64,
}

impl Footprint {
    fn corners(&self) -> [[f64; 2]; 4] {
        let (c, s) = (self.heading.cos(), self.heading.sin());
        let (hl, hw) = (self.length_m / 2.0, self.width_m / 2.0);
        let at = |a: f64, b: f64| [self.x + a * c - b * s, self.y + a * s + b * c];
        [at(hl, hw), at(hl, -hw), at(-hl, -hw), at(-hl, hw)]
    }

    fn axes(&self) -> [[f64; 2]; 2] {
        let (c, s) = (self.heading.cos(), self.heading.sin());
        [[c, s], [-s, c]]
    }

    /// True if the two rectangles overlap (touching counts as no overlap).
    pub fn overlaps(&self, other: &Footprint) -> bool {
        let (a, b) = (self.corners(), other.corners());
        for axis in self.axes().into_iter().chain(other.axes()) {
            let project = |pts: &[[f64; 2]; 4]| {
                pts.iter().map(|p| p[0] * axis[0] + p[1] * axis[1]).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
            };
            let (a0, a1) = project(&a);
            let (b0, b1) = project(&b);
            if a1 <= b0 || b1 <= a0 {
                return false;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(x: f64, y: f64, heading: f64) -> Footprint {
        Footprint { x, y, heading, length_m: 4.5, width_m: 1.8 }
    }

    #[test]
    fn same_lane_bumper_contact() {
        assert!(car(0.0, 0.0, 0.0).overlaps(&car(4.4, 0.0, 0.0)));
        assert!(!car(0.0, 0.0, 0.0).overlaps(&car(4.6, 0.0, 0.0)));
    }

    #[test]
    fn adjacent_lanes_do_not_touch_but_a_cut_in_does() {
        assert!(!car(0.0, 0.0, 0.0).overlaps(&car(1.0, 3.66, 0.0)));
        assert!(car(0.0, 0.0, 0.0).overlaps(&car(1.0, 1.7, 0.0)));
    }

    #[test]
    fn a_turned_car_reaches_further() {
        // Side by side with 0.2 m clearance; turning one by 20 degrees makes its corner intrude.
        assert!(!car(0.0, 0.0, 0.0).overlaps(&car(0.0, 2.0, 0.0)));
        assert!(car(0.0, 0.0, 0.0).overlaps(&car(0.0, 2.0, 20f64.to_radians())));
    }
}
