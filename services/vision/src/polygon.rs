//! The pitch region's polygon work in Rust, each as the OpenCV 4.6 call it replaces gives it,
//! point for point and pixel for pixel: the convex hull of the region's border points (its
//! start and its order too, as they go into the features message), its fill into the region
//! mask, its simpler outline, and the shot test of the image centre against that outline.
//! Through the binding each of these calls allocated (every array argument boxed, and
//! OpenCV's own buffers); here the buffers are kept.

use opencv::core::Point;

/// Buffers for [`Hull::of`], kept between frames.
#[derive(Debug, Default)]
pub struct Hull {
    /// The points' indices, sorted by x, then y, then index.
    order: Vec<u32>,
    /// The half-hulls' stacks (indices into `order`), and the shift's scratch.
    stack: Vec<i32>,
    /// The hull as indices into the points.
    indices: Vec<i32>,
}

impl Hull {
    /// `hull` = the convex hull of `points`, clockwise in image coordinates (y down), as
    /// `imgproc::convex_hull(points, hull, true, true)`: Sklansky's scan over the points
    /// sorted by x, its upper and lower halves from the leftmost point, then turned so that
    /// the points' indices run up or down where they can.
    pub fn of(&mut self, points: &[Point], hull: &mut Vec<Point>) {
        hull.clear();
        let total = points.len();
        if total == 0 {
            return;
        }
        self.order.clear();
        self.order.extend(0..total as u32);
        self.order
            .sort_unstable_by_key(|&i| (points[i as usize].x, points[i as usize].y, i));
        let at = |k: i32| points[self.order[k as usize] as usize];
        let (mut miny, mut maxy) = (0usize, 0usize);
        for k in 1..total {
            let y = at(k as i32).y;
            if at(miny as i32).y > y {
                miny = k;
            }
            if at(maxy as i32).y < y {
                maxy = k;
            }
        }
        self.stack.clear();
        self.stack.resize(total + 2, 0);
        self.indices.clear();
        let last = total as i32 - 1;
        if at(0) == at(last) {
            self.indices.push(0);
        } else {
            let order = &self.order;
            let stack = &mut self.stack;
            let out = &mut self.indices;
            // Each half-hull is a stack (its start in `stack`, its length), scanned from the
            // leftmost or the rightmost point.
            // The upper half: to the lowest point in the image (the largest y).
            let left = sklansky(points, order, 0, maxy as i32, stack, -1, 1);
            let upper_left = (0, left as usize);
            let right = sklansky(
                points,
                order,
                last,
                maxy as i32,
                &mut stack[left as usize..],
                -1,
                -1,
            );
            let upper_right = (left as usize, right as usize);
            gather(out, order, stack, upper_left, upper_right);
            let stop = if upper_right.1 > 2 {
                stack[upper_right.0 + 1]
            } else if upper_left.1 > 2 {
                stack[upper_left.1 - 2]
            } else {
                -1
            };
            // The lower half, the other way round for a clockwise hull: from the rightmost.
            let left = sklansky(points, order, 0, miny as i32, stack, 1, -1);
            let mut lower_left = (0, left as usize);
            let right = sklansky(
                points,
                order,
                last,
                miny as i32,
                &mut stack[left as usize..],
                1,
                1,
            );
            let mut lower_right = (left as usize, right as usize);
            if stop >= 0 {
                let check = if lower_right.1 > 2 {
                    stack[lower_right.0 + 1]
                } else if lower_right.1 + lower_left.1 > 2 {
                    stack[lower_left.0 + 2 - lower_right.1]
                } else {
                    -1
                };
                if check == stop || (check >= 0 && at(check) == at(stop)) {
                    // Every point on one line: the lower half is the upper one mirrored.
                    lower_right.1 = lower_right.1.min(2);
                    lower_left.1 = lower_left.1.min(2);
                }
            }
            gather(out, order, stack, lower_right, lower_left);
            turn_to_run(out, stack);
        }
        hull.extend(self.indices.iter().map(|&i| points[i as usize]));
    }
}

/// Appends a hull's half as OpenCV joins its two scans: `first`'s points but its last (the
/// turning point, which `second` ends at too), then `second`'s backwards but its first
/// (`first`'s start); each `(start in stack, length)`, as points' original indices.
fn gather(
    out: &mut Vec<i32>,
    order: &[u32],
    stack: &[i32],
    first: (usize, usize),
    second: (usize, usize),
) {
    let original = |k: i32| order[k as usize] as i32;
    for &k in &stack[first.0..first.0 + first.1.saturating_sub(1)] {
        out.push(original(k));
    }
    for &k in stack[second.0 + 1.min(second.1)..second.0 + second.1]
        .iter()
        .rev()
    {
        out.push(original(k));
    }
}

/// OpenCV's `CV_SIGN`.
fn sign(v: i64) -> i32 {
    (v > 0) as i32 - (v < 0) as i32
}

/// One half-hull by Sklansky's scan over `order[start..=end]` (either way), onto `stack`;
/// returns its length. `nsign` is the sign of the y steps it passes over, `sign2` the
/// convexity it keeps.
fn sklansky(
    points: &[Point],
    order: &[u32],
    start: i32,
    end: i32,
    stack: &mut [i32],
    nsign: i32,
    sign2: i32,
) -> i32 {
    let at = |k: i32| points[order[k as usize] as usize];
    let incr = if end > start { 1 } else { -1 };
    let (mut pprev, mut pcur, mut pnext) = (start, start + incr, start + 2 * incr);
    if start == end || at(start) == at(end) {
        stack[0] = start;
        return 1;
    }
    stack[0] = pprev;
    stack[1] = pcur;
    stack[2] = pnext;
    let mut size = 3usize;
    let after = end + incr;
    while pnext != after {
        let (prev, cur, next) = (at(pprev), at(pcur), at(pnext));
        let by = next.y - cur.y;
        if sign(i64::from(by)) != nsign {
            let ax = cur.x - prev.x;
            let bx = next.x - cur.x;
            let ay = cur.y - prev.y;
            let convexity = i64::from(ay) * i64::from(bx) - i64::from(ax) * i64::from(by);
            if sign(convexity) == sign2 && (ax != 0 || ay != 0) {
                pprev = pcur;
                pcur = pnext;
                pnext += incr;
                stack[size] = pnext;
                size += 1;
            } else if pprev == start {
                pcur = pnext;
                stack[1] = pcur;
                pnext += incr;
                stack[2] = pnext;
            } else {
                stack[size - 2] = pnext;
                pcur = pprev;
                pprev = stack[size - 4];
                size -= 1;
            }
        } else {
            pnext += incr;
            stack[size - 1] = pnext;
        }
    }
    size as i32 - 1
}

/// Turns the hull's indices round so that they run up or down from the start, when turning
/// can make them (as OpenCV's last step does); `scratch` has room for them all.
fn turn_to_run(hull: &mut [i32], scratch: &mut [i32]) {
    let n = hull.len();
    if n < 3 {
        return;
    }
    let (mut min_i, mut max_i, mut lt) = (0usize, 0usize, 0usize);
    for i in 1..n {
        let idx = hull[i];
        lt += usize::from(hull[i - 1] < idx);
        if lt > 1 && lt + 2 <= i {
            break;
        }
        if idx < hull[min_i] {
            min_i = i;
        }
        if idx > hull[max_i] {
            max_i = i;
        }
    }
    let dist = max_i.abs_diff(min_i);
    if !((dist == 1 || dist == n - 1) && (lt <= 1 || lt + 2 >= n)) {
        return;
    }
    let ascending = (max_i + 1) % n == min_i;
    let i0 = if ascending { min_i } else { max_i };
    if i0 == 0 {
        return;
    }
    let mut j = i0;
    let mut i = 0;
    while i < n {
        let cur = hull[j];
        scratch[i] = cur;
        let next_j = if j + 1 < n { j + 1 } else { 0 };
        if i < n - 1 && ascending != (cur < hull[next_j]) {
            break;
        }
        j = next_j;
        i += 1;
    }
    if i == n {
        hull.copy_from_slice(&scratch[..n]);
    }
}

/// Fills the polygon `v` into the one-byte image `image` (`width` x `height`, rows
/// contiguous) with 255, as `imgproc::fill_convex_poly(image, v, 255, LINE_8, 0)`: its
/// edges drawn as 8-connected lines, then each row filled between the two edges met going
/// round from the top vertex both ways (16-bit fixed point, each end rounded). Every vertex
/// must lie inside the image (the hull of a mask's border points does).
pub fn fill_convex(image: &mut [u8], width: usize, height: usize, v: &[Point]) {
    const SHIFT: u32 = 16;
    const HALF: i64 = 1 << (SHIFT - 1);
    let n = v.len();
    if n == 0 {
        return;
    }
    assert!(
        image.len() >= width * height,
        "an image smaller than its size"
    );
    assert!(
        v.iter()
            .all(|p| (p.x as u32 as usize) < width && (p.y as u32 as usize) < height),
        "a polygon vertex outside the {width}x{height} image"
    );
    let (mut ymin, mut ymax, mut top) = (v[0].y, v[0].y, 0usize);
    let mut p0 = v[n - 1];
    for (i, &p) in v.iter().enumerate() {
        if p.y < ymin {
            ymin = p.y;
            top = i;
        }
        ymax = ymax.max(p.y);
        line(image, width, p0, p);
        p0 = p;
    }
    if n < 3 {
        return;
    }
    #[derive(Clone, Copy)]
    struct Edge {
        idx: usize,
        step: usize,
        x: i64,
        dx: i64,
        end_y: i32,
    }
    let start = Edge {
        idx: top,
        step: 1,
        x: -(1 << SHIFT),
        dx: 0,
        end_y: ymin,
    };
    let mut edges = [
        start,
        Edge {
            step: n - 1,
            ..start
        },
    ];
    let mut left_to_walk = n as i64;
    let mut y = ymin;
    loop {
        for e in &mut edges {
            if y < e.end_y {
                continue;
            }
            let mut idx0 = e.idx;
            let mut idx = (idx0 + e.step) % n;
            loop {
                let walked = left_to_walk;
                left_to_walk -= 1;
                if walked <= 0 {
                    break;
                }
                let ty = v[idx].y;
                if ty > y {
                    let xs = i64::from(v[idx0].x) << SHIFT;
                    let xe = i64::from(v[idx].x) << SHIFT;
                    let rows = i64::from(ty - y);
                    e.end_y = ty;
                    e.dx = ((xe - xs) * 2 + rows) / (2 * rows);
                    e.x = xs;
                    e.idx = idx;
                    break;
                }
                idx0 = idx;
                idx = (idx + e.step) % n;
            }
        }
        if left_to_walk < 0 {
            break;
        }
        let (l, r) = if edges[0].x > edges[1].x {
            (1, 0)
        } else {
            (0, 1)
        };
        let x1 = ((edges[l].x + HALF) >> SHIFT).max(0);
        let x2 = ((edges[r].x + HALF) >> SHIFT).min(width as i64 - 1);
        if x1 <= x2 {
            let row = y as usize * width;
            image[row + x1 as usize..=row + x2 as usize].fill(255);
        }
        edges[0].x += edges[0].dx;
        edges[1].x += edges[1].dx;
        y += 1;
        if y > ymax.min(height as i32 - 1) {
            break;
        }
    }
}

/// An 8-connected line from `a` to `b`, both inside the image, drawn left to right as
/// OpenCV's line iterator steps it (Bresenham, the minor step taken while the error is
/// negative).
fn line(image: &mut [u8], width: usize, a: Point, b: Point) {
    let (mut dx, mut dy) = (b.x - a.x, b.y - a.y);
    let mut p = a;
    if dx < 0 {
        dx = -dx;
        dy = -dy;
        p = b;
    }
    let y_step = if dy < 0 { -1 } else { 1 };
    dy = dy.abs();
    let steep = dy > dx;
    let (major, minor) = if steep { (dy, dx) } else { (dx, dy) };
    let mut err = major - 2 * minor;
    for _ in 0..=major {
        image[p.y as usize * width + p.x as usize] = 255;
        let minor_step = err < 0;
        err += -2 * minor + if minor_step { 2 * major } else { 0 };
        if steep {
            p.y += y_step;
            p.x += i32::from(minor_step);
        } else {
            p.x += 1;
            p.y += if minor_step { y_step } else { 0 };
        }
    }
}

/// Buffers for [`simplify_closed`], kept between frames.
#[derive(Debug, Default)]
pub struct Simplify {
    stack: Vec<(usize, usize)>,
}

impl Simplify {
    /// `out` = the closed curve `curve` simplified within `eps` pixels, as
    /// `imgproc::approx_poly_dp(curve, out, eps, true)`: Ramer-Douglas-Peucker from two
    /// points nearly farthest apart, then the points left on an almost straight line
    /// removed.
    pub fn closed(&mut self, curve: &[Point], eps: f64, out: &mut Vec<Point>) {
        out.clear();
        let count = curve.len();
        if count == 0 {
            return;
        }
        out.resize(count, Point::default());
        let stack = &mut self.stack;
        stack.clear();
        let eps = eps * eps;
        let mut written = 0usize;
        let mut write = |out: &mut Vec<Point>, p: Point| {
            out[written] = p;
            written += 1;
        };
        let next = |pos: usize| if pos + 1 >= count { 0 } else { pos + 1 };
        // 1. Two points nearly farthest apart: from the first, the farthest, three times.
        let mut far = 0usize;
        let mut pos = 0usize;
        let mut start_pt = Point::new(-1_000_000, -1_000_000);
        let mut le_eps = false;
        for _ in 0..3 {
            let mut max_dist = 0.0;
            pos = (pos + far) % count;
            start_pt = curve[pos];
            pos = next(pos);
            for j in 1..count {
                let pt = curve[pos];
                pos = next(pos);
                let dx = f64::from(pt.x - start_pt.x);
                let dy = f64::from(pt.y - start_pt.y);
                let dist = dx * dx + dy * dy;
                if dist > max_dist {
                    max_dist = dist;
                    far = j;
                }
            }
            le_eps = max_dist <= eps;
        }
        // 2. The two halves between them.
        if le_eps {
            write(out, start_pt);
        } else {
            let first = pos % count;
            let second = (far + first) % count;
            stack.push((second, first));
            stack.push((first, second));
        }
        // 3. Each slice split at its farthest point from its chord, or kept as its start.
        let mut split = far;
        while let Some((start, end)) = stack.pop() {
            let end_pt = curve[end];
            let mut pos = start;
            let mut start_pt = curve[pos];
            pos = next(pos);
            let le_eps = if pos != end {
                let dx = f64::from(end_pt.x - start_pt.x);
                let dy = f64::from(end_pt.y - start_pt.y);
                let mut max_dist = 0.0;
                while pos != end {
                    let pt = curve[pos];
                    pos = next(pos);
                    let dist = (f64::from(pt.y - start_pt.y) * dx
                        - f64::from(pt.x - start_pt.x) * dy)
                        .abs();
                    if dist > max_dist {
                        max_dist = dist;
                        split = (pos + count - 1) % count;
                    }
                }
                max_dist * max_dist <= eps * (dx * dx + dy * dy)
            } else {
                start_pt = curve[start];
                true
            };
            if le_eps {
                write(out, start_pt);
            } else {
                stack.push((split, end));
                stack.push((start, split));
            }
        }
        // 4. Points on an almost straight line between their neighbours removed.
        let count = written;
        let next = |pos: usize| if pos + 1 >= count { 0 } else { pos + 1 };
        let mut kept = count;
        let mut pos = count - 1;
        let mut start_pt = out[pos];
        pos = next(pos);
        let mut wpos = pos;
        let mut pt = out[pos];
        pos = next(pos);
        let mut i = 0;
        while i < count && kept > 2 {
            let end_pt = out[pos];
            pos = next(pos);
            let dx = f64::from(end_pt.x - start_pt.x);
            let dy = f64::from(end_pt.y - start_pt.y);
            let dist =
                (f64::from(pt.x - start_pt.x) * dy - f64::from(pt.y - start_pt.y) * dx).abs();
            let inner = f64::from(
                (pt.x - start_pt.x) * (end_pt.x - pt.x) + (pt.y - start_pt.y) * (end_pt.y - pt.y),
            );
            if dist * dist <= 0.5 * eps * (dx * dx + dy * dy)
                && dx != 0.0
                && dy != 0.0
                && inner >= 0.0
            {
                kept -= 1;
                out[wpos] = end_pt;
                start_pt = end_pt;
                wpos = next(wpos);
                pt = out[pos];
                pos = next(pos);
                i += 2;
                continue;
            }
            out[wpos] = pt;
            start_pt = pt;
            wpos = next(wpos);
            pt = end_pt;
            i += 1;
        }
        out.truncate(kept);
    }
}

/// Whether `pt` lies inside `polygon` or on its outline, as
/// `imgproc::point_polygon_test(polygon, pt, false) >= 0` (crossings counted; a point on
/// an edge or a vertex is on it): in whole numbers when `pt` is whole, as OpenCV does, in
/// `f32` and `f64` otherwise.
pub fn contains(polygon: &[Point], pt: [f32; 2]) -> bool {
    let Some(&last) = polygon.last() else {
        return false;
    };
    let whole = [pt[0].round_ties_even(), pt[1].round_ties_even()];
    let mut crossings = 0u32;
    if whole == pt {
        let (x, y) = (pt[0] as i32, pt[1] as i32);
        let mut v = last;
        for &next in polygon {
            let v0 = v;
            v = next;
            if (v0.y <= y && v.y <= y) || (v0.y > y && v.y > y) || (v0.x < x && v.x < x) {
                if y == v.y
                    && (x == v.x
                        || (y == v0.y && ((v0.x <= x && x <= v.x) || (v.x <= x && x <= v0.x))))
                {
                    return true;
                }
                continue;
            }
            let mut dist = i64::from(y - v0.y) * i64::from(v.x - v0.x)
                - i64::from(x - v0.x) * i64::from(v.y - v0.y);
            if dist == 0 {
                return true;
            }
            if v.y < v0.y {
                dist = -dist;
            }
            crossings += u32::from(dist > 0);
        }
    } else {
        let (x, y) = (pt[0], pt[1]);
        let f = |p: Point| [p.x as f32, p.y as f32];
        let mut v = f(last);
        for &next in polygon {
            let v0 = v;
            v = f(next);
            if (v0[1] <= y && v[1] <= y) || (v0[1] > y && v[1] > y) || (v0[0] < x && v[0] < x) {
                if y == v[1]
                    && (x == v[0]
                        || (y == v0[1] && ((v0[0] <= x && x <= v[0]) || (v[0] <= x && x <= v0[0]))))
                {
                    return true;
                }
                continue;
            }
            let mut dist = f64::from(y - v0[1]) * f64::from(v[0] - v0[0])
                - f64::from(x - v0[0]) * f64::from(v[1] - v0[1]);
            if dist == 0.0 {
                return true;
            }
            if v[1] < v0[1] {
                dist = -dist;
            }
            crossings += u32::from(dist > 0.0);
        }
    }
    crossings % 2 == 1
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{CV_8UC1, Mat, MatTraitConstManual, Point2f, Scalar, Vector};
    use opencv::imgproc;
    use rand::{Rng, SeedableRng};

    /// Seeded point sets inside `w` x `h`: scattered, clustered (with repeats), on a few
    /// lines (collinear runs, every point on one line), a single point repeated, and the
    /// border points of a seeded mask's regions (what the pitch region gives the hull).
    fn points(seed: u64, w: i32, h: i32) -> Vec<Point> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n = match seed % 5 {
            0 => rng.gen_range(1..6),
            _ => rng.gen_range(1..400),
        };
        match seed % 7 {
            0 | 1 => (0..n)
                .map(|_| Point::new(rng.gen_range(0..w), rng.gen_range(0..h)))
                .collect(),
            2 => {
                let (cx, cy) = (rng.gen_range(0..w), rng.gen_range(0..h));
                (0..n)
                    .map(|_| {
                        Point::new(
                            (cx + rng.gen_range(-3..=3)).clamp(0, w - 1),
                            (cy + rng.gen_range(-3..=3)).clamp(0, h - 1),
                        )
                    })
                    .collect()
            }
            3 => {
                // On one line: horizontal, vertical or slanted, each point maybe twice.
                let (x0, y0) = (rng.gen_range(0..w), rng.gen_range(0..h));
                let (dx, dy) = [(1, 0), (0, 1), (1, 1), (2, -1), (-1, 3)][rng.gen_range(0..5)];
                (0..n)
                    .map(|_| {
                        let t = rng.gen_range(-40..40);
                        Point::new((x0 + t * dx).clamp(0, w - 1), (y0 + t * dy).clamp(0, h - 1))
                    })
                    .collect()
            }
            4 => vec![Point::new(rng.gen_range(0..w), rng.gen_range(0..h)); n],
            _ => {
                // A mask's region borders, as the pitch region takes them.
                let mut mask = vec![0u8; (w * h) as usize];
                for _ in 0..rng.gen_range(1..6) {
                    let (x0, y0) = (rng.gen_range(0..w), rng.gen_range(0..h));
                    let (x1, y1) = (rng.gen_range(x0..w), rng.gen_range(y0..h));
                    for y in y0..=y1 {
                        for x in x0..=x1 {
                            if rng.gen_bool(0.97) {
                                mask[(y * w + x) as usize] = 255;
                            }
                        }
                    }
                }
                let mut borders = crate::borders::Borders::default();
                borders.find(&mask, w as usize);
                let mut all = Vec::new();
                for i in 0..borders.len() {
                    all.extend_from_slice(borders.border(i));
                }
                if all.is_empty() {
                    all.push(Point::new(0, 0));
                }
                all
            }
        }
    }

    /// Seed `seed`'s image size and polygon in it: the hull of [`points`] (what vision
    /// works on) or, every third seed, the first `take` of them as they come (not convex,
    /// repeated, collinear).
    fn polygon(seed: u64, take: usize, hull: &mut Hull, out: &mut Vec<Point>) -> (i32, i32) {
        let (w, h) = (1 + (seed % 97) as i32, 1 + (seed * 7 % 71) as i32);
        let pts = points(seed, w, h);
        if seed.is_multiple_of(3) {
            out.clear();
            out.extend(pts.iter().take(take));
        } else {
            hull.of(&pts, out);
        }
        (w, h)
    }

    fn opencv_hull(points: &[Point]) -> Vec<Point> {
        let mut hull = Vector::<Point>::new();
        imgproc::convex_hull(&Vector::from_slice(points), &mut hull, true, true).unwrap();
        hull.iter().collect()
    }

    #[test]
    fn the_hull_is_opencvs_point_for_point_and_in_its_order() {
        let mut hull = Hull::default();
        let mut ours = Vec::new();
        for seed in 0..3000u64 {
            let (w, h) = (1 + (seed % 97) as i32, 1 + (seed * 7 % 71) as i32);
            let pts = points(seed, w, h);
            hull.of(&pts, &mut ours);
            assert_eq!(ours, opencv_hull(&pts), "seed {seed}, {} points", pts.len());
        }
        hull.of(&[], &mut ours);
        assert!(ours.is_empty());
    }

    #[test]
    fn the_fill_is_opencvs_pixel_for_pixel() {
        let mut hull = Hull::default();
        let mut poly = Vec::new();
        for seed in 0..3000u64 {
            // Not only hulls: the same steps must give the same pixels on any polygon.
            let (w, h) = polygon(seed, 12, &mut hull, &mut poly);
            let mut want =
                Mat::new_rows_cols_with_default(h, w, CV_8UC1, Scalar::all(0.0)).unwrap();
            imgproc::fill_convex_poly(
                &mut want,
                &Vector::from_slice(&poly),
                Scalar::all(255.0),
                imgproc::LINE_8,
                0,
            )
            .unwrap();
            let mut ours = vec![0u8; (w * h) as usize];
            fill_convex(&mut ours, w as usize, h as usize, &poly);
            let want = want.data_bytes().unwrap();
            let differ = ours.iter().zip(want).filter(|(a, b)| a != b).count();
            assert_eq!(differ, 0, "seed {seed}, {w}x{h}, polygon {poly:?}");
        }
    }

    #[test]
    fn the_simpler_outline_is_opencvs_point_for_point() {
        let (mut hull, mut simplify) = (Hull::default(), Simplify::default());
        let (mut curve, mut ours) = (Vec::new(), Vec::new());
        for seed in 0..3000u64 {
            let (w, h) = (1 + (seed % 197) as i32, 1 + (seed * 7 % 171) as i32);
            let pts = points(seed, w, h);
            // Hulls (what vision simplifies) and, every other time, a region's own border.
            if seed.is_multiple_of(2) {
                curve.clear();
                curve.extend_from_slice(&pts);
            } else {
                hull.of(&pts, &mut curve);
            }
            for eps in [0.0, 0.5, 1.5, 2.25, 7.6, 40.0] {
                simplify.closed(&curve, eps, &mut ours);
                let mut want = Vector::<Point>::new();
                imgproc::approx_poly_dp(&Vector::from_slice(&curve), &mut want, eps, true).unwrap();
                assert_eq!(
                    ours,
                    want.iter().collect::<Vec<_>>(),
                    "seed {seed}, eps {eps}, curve {curve:?}"
                );
            }
        }
    }

    #[test]
    fn a_point_is_inside_as_opencv_tests_it() {
        let mut hull = Hull::default();
        let mut poly = Vec::new();
        let mut inside = [0usize; 2];
        for seed in 0..1500u64 {
            let (w, h) = polygon(seed, 9, &mut hull, &mut poly);
            let contour = Vector::from_slice(&poly);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0xface);
            for k in 0..40 {
                // Whole points (the integer branch), halves (an odd image's centre), and
                // the vertices themselves.
                let pt = match k % 4 {
                    0 => [
                        rng.gen_range(-2..w + 2) as f32,
                        rng.gen_range(-2..h + 2) as f32,
                    ],
                    1 => [
                        rng.gen_range(-2..w + 2) as f32 + 0.5,
                        rng.gen_range(-2..h + 2) as f32 + 0.5 * (k % 8 / 4) as f32,
                    ],
                    2 => {
                        let v = poly[rng.gen_range(0..poly.len())];
                        [v.x as f32, v.y as f32]
                    }
                    _ => [
                        rng.gen_range(-2.0..w as f32 + 2.0),
                        rng.gen_range(-2.0..h as f32 + 2.0),
                    ],
                };
                let want = imgproc::point_polygon_test(&contour, Point2f::new(pt[0], pt[1]), false)
                    .unwrap()
                    >= 0.0;
                assert_eq!(contains(&poly, pt), want, "seed {seed}, {pt:?} in {poly:?}");
                inside[usize::from(want)] += 1;
            }
        }
        assert!(inside[0] > 1000 && inside[1] > 1000, "{inside:?}");
        assert!(!contains(&[], [0.0, 0.0]));
    }
}
