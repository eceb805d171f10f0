//! The baseline the particle filter is measured against: boxes matched frame to frame by
//! their overlap, greedily, with no motion model and no memory.

/// The baseline: each box takes the previous frame's box it overlaps most (intersection over
/// union at least `MIN_IOU`, best pairs first), or a new id; an unmatched track ends at once.
#[derive(Debug, Default)]
pub struct GreedyIou {
    tracks: Vec<(u32, [f32; 4])>,
    next_id: u32,
}

const MIN_IOU: f32 = 0.3;

pub fn iou(a: [f32; 4], b: [f32; 4]) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let area = |r: [f32; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

impl GreedyIou {
    pub fn reset(&mut self) {
        self.tracks.clear();
    }

    pub fn step(&mut self, boxes: &[[f32; 4]]) -> &[(u32, [f32; 4])] {
        let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
        for (i, (_, t)) in self.tracks.iter().enumerate() {
            for (j, b) in boxes.iter().enumerate() {
                let o = iou(*t, *b);
                if o >= MIN_IOU {
                    pairs.push((o, i, j));
                }
            }
        }
        pairs.sort_by(|a, b| b.0.total_cmp(&a.0).then((a.1, a.2).cmp(&(b.1, b.2))));
        let mut ids = vec![None; boxes.len()];
        let mut used = vec![false; self.tracks.len()];
        for (_, i, j) in pairs {
            if !used[i] && ids[j].is_none() {
                used[i] = true;
                ids[j] = Some(self.tracks[i].0);
            }
        }
        self.tracks = boxes
            .iter()
            .zip(ids)
            .map(|(b, id)| {
                let id = id.unwrap_or_else(|| {
                    self.next_id += 1;
                    self.next_id
                });
                (id, *b)
            })
            .collect();
        &self.tracks
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlapping_boxes_keep_their_ids_and_a_jump_gets_a_new_one() {
        let mut b = GreedyIou::default();
        let first: Vec<u32> = b
            .step(&[[0.0, 0.0, 10.0, 20.0], [50.0, 0.0, 60.0, 20.0]])
            .iter()
            .map(|t| t.0)
            .collect();
        let second: Vec<u32> = b
            .step(&[[52.0, 0.0, 62.0, 20.0], [1.0, 0.0, 11.0, 20.0]])
            .iter()
            .map(|t| t.0)
            .collect();
        assert_eq!(second, [first[1], first[0]]);
        // A box that moved more than its overlap allows is someone new.
        let third = b.step(&[[30.0, 0.0, 40.0, 20.0]])[0].0;
        assert!(!first.contains(&third));
        assert!((iou([0.0, 0.0, 10.0, 10.0], [5.0, 0.0, 15.0, 10.0]) - 1.0 / 3.0).abs() < 1e-6);
    }
}
