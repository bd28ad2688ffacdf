//! The arc tests of evFAST (Mueggler et al. 2017) and Arc* (Alzugaray & Chli 2018) on
//! the two Bresenham circles around an event in its polarity's surface of active events:
//! an event is a corner when, on both circles, the newest timestamps form one contiguous
//! arc of a corner's length (3–6 of 16 pixels on the inner circle, 4–8 of 20 on the outer).

/// The inner circle (radius 3), in order around the centre.
pub const INNER: [(i32, i32); 16] = [
    (0, 3),
    (1, 3),
    (2, 2),
    (3, 1),
    (3, 0),
    (3, -1),
    (2, -2),
    (1, -3),
    (0, -3),
    (-1, -3),
    (-2, -2),
    (-3, -1),
    (-3, 0),
    (-3, 1),
    (-2, 2),
    (-1, 3),
];

/// The outer circle (radius 4), in order around the centre.
pub const OUTER: [(i32, i32); 20] = [
    (0, 4),
    (1, 4),
    (2, 3),
    (3, 2),
    (4, 1),
    (4, 0),
    (4, -1),
    (3, -2),
    (2, -3),
    (1, -4),
    (0, -4),
    (-1, -4),
    (-2, -3),
    (-3, -2),
    (-4, -1),
    (-4, 0),
    (-4, 1),
    (-3, 2),
    (-2, 3),
    (-1, 4),
];

/// Arc lengths that make a corner on [`INNER`].
pub const INNER_ARC: (usize, usize) = (3, 6);
/// Arc lengths that make a corner on [`OUTER`].
pub const OUTER_ARC: (usize, usize) = (4, 8);

/// evFAST's test on one circle's timestamps: some contiguous arc whose length is within
/// `lengths` holds timestamps all newer than every other timestamp of the circle.
pub fn fast_arc(values: &[i64], lengths: (usize, usize)) -> bool {
    let n = values.len();
    (0..n).any(|start| {
        (lengths.0..=lengths.1).any(|len| {
            let oldest_inside = (0..len).map(|k| values[(start + k) % n]).min().expect("len ≥ 1");
            (len..n).all(|k| values[(start + k) % n] < oldest_inside)
        })
    })
}

/// Arc*'s test on one circle's timestamps: an arc grown from the newest element, each
/// step towards the newer of its two neighbours; its length is the last step that
/// reached an element no older than the arc's oldest so far. A corner when that length
/// is a corner's (`lengths`), or when its complement is (a corner of more than 180°).
pub fn arc_star(values: &[i64], lengths: (usize, usize)) -> bool {
    let n = values.len();
    let newest = (0..n).max_by_key(|&i| (values[i], std::cmp::Reverse(i))).expect("a circle");
    let mut ahead = (newest + 1) % n;
    let mut behind = (newest + n - 1) % n;
    // The oldest of each side's elements up to its frontier, frontier included.
    let mut ahead_oldest = values[ahead];
    let mut behind_oldest = values[behind];
    let mut arc_oldest = values[newest];
    let mut length = lengths.0;
    for step in 1..n {
        let take_ahead = values[ahead] > values[behind];
        let (frontier, side_oldest) =
            if take_ahead { (values[ahead], ahead_oldest) } else { (values[behind], behind_oldest) };
        // The first steps up to the shortest corner are taken unconditionally.
        if step < lengths.0 {
            arc_oldest = arc_oldest.min(side_oldest);
        } else if frontier >= arc_oldest {
            length = step + 1;
            arc_oldest = arc_oldest.min(side_oldest);
        }
        if take_ahead {
            ahead = (ahead + 1) % n;
            ahead_oldest = ahead_oldest.min(values[ahead]);
        } else {
            behind = (behind + n - 1) % n;
            behind_oldest = behind_oldest.min(values[behind]);
        }
    }
    length <= lengths.1 || (n - lengths.1..=n - lengths.0).contains(&length)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Timestamps of `circle` where the pixels with `newer(dx, dy)` fired at 100 and the
    /// rest at 0.
    fn values(circle: &[(i32, i32)], newer: impl Fn(i32, i32) -> bool) -> Vec<i64> {
        circle.iter().map(|&(dx, dy)| if newer(dx, dy) { 100 } else { 0 }).collect()
    }

    #[test]
    fn a_right_angle_is_a_corner_and_a_straight_edge_is_not() {
        let quadrant = |dx: i32, dy: i32| dx > 0 && dy > 0;
        let half = |dx: i32, _| dx > 0;
        for (circle, arc) in [(&INNER[..], INNER_ARC), (&OUTER[..], OUTER_ARC)] {
            assert!(fast_arc(&values(circle, quadrant), arc));
            assert!(arc_star(&values(circle, quadrant), arc));
            assert!(!fast_arc(&values(circle, half), arc));
            assert!(!arc_star(&values(circle, half), arc));
        }
    }

    #[test]
    fn arc_star_also_takes_corners_wider_than_a_half_turn() {
        // Three quadrants newer: the older arc is a corner's length, the newer its complement.
        let wide = |dx: i32, dy: i32| !(dx < 0 && dy < 0);
        for (circle, arc) in [(&INNER[..], INNER_ARC), (&OUTER[..], OUTER_ARC)] {
            assert!(arc_star(&values(circle, wide), arc));
            assert!(!fast_arc(&values(circle, wide), arc), "evFAST takes only the newer arc");
        }
    }
}
