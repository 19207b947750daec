//! A bounding-volume hierarchy over the solids of a scene (world-space axis-aligned boxes).
//!
//! A room holds tens of solids; testing each of them per ray would dominate the frame time, so
//! rays descend a binary tree of boxes built by median splits and test a handful of solids.

use super::math::V3;

/// An axis-aligned box in world coordinates (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    pub min: V3,
    pub max: V3,
}

impl Aabb {
    pub const EMPTY: Aabb = Aabb {
        min: V3::new(f32::INFINITY, f32::INFINITY, f32::INFINITY),
        max: V3::new(f32::NEG_INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY),
    };

    pub fn union(self, o: Aabb) -> Aabb {
        Aabb {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
        }
    }

    pub fn centre(&self) -> V3 {
        (self.min + self.max) * 0.5
    }

    /// Ray parameter at which the ray `origin + t dir` enters the box, if it meets the box
    /// within [`t_min`, `t_max`]. `inv_dir` is 1 / dir per axis (infinities allowed).
    #[inline]
    pub fn entry(&self, origin: V3, inv_dir: V3, t_min: f32, t_max: f32) -> Option<f32> {
        let t1 = (self.min - origin).mul_elem(inv_dir);
        let t2 = (self.max - origin).mul_elem(inv_dir);
        let near = t1.min(t2);
        let far = t1.max(t2);
        let enter = near.x.max(near.y).max(near.z).max(t_min);
        let exit = far.x.min(far.y).min(far.z).min(t_max);
        (enter <= exit).then_some(enter)
    }
}

#[derive(Debug, Clone)]
struct Node {
    bounds: Aabb,
    /// Leaf: index of the first item in `Bvh::items`; inner node: index of the left child
    /// (the right child follows the left subtree, at `right`).
    first_or_left: u32,
    /// Leaf: number of items (> 0); inner node: 0.
    count: u32,
    right: u32,
}

/// The tree: nodes in depth-first order and the item (solid) indices its leaves point into.
#[derive(Debug, Clone, Default)]
pub struct Bvh {
    nodes: Vec<Node>,
    items: Vec<u32>,
}

const LEAF_SIZE: usize = 2;

impl Bvh {
    /// Builds the tree over `boxes` (one per solid, indexed as given).
    pub fn build(boxes: &[Aabb]) -> Bvh {
        let mut bvh = Bvh {
            nodes: Vec::with_capacity(2 * boxes.len()),
            items: (0..boxes.len() as u32).collect(),
        };
        if !boxes.is_empty() {
            bvh.build_node(boxes, 0, boxes.len());
        }
        bvh
    }

    /// Builds the node over `items[start..end]` and returns its index.
    fn build_node(&mut self, boxes: &[Aabb], start: usize, end: usize) -> u32 {
        let bounds = self.items[start..end]
            .iter()
            .fold(Aabb::EMPTY, |b, &i| b.union(boxes[i as usize]));
        let index = self.nodes.len() as u32;
        self.nodes.push(Node {
            bounds,
            first_or_left: start as u32,
            count: (end - start) as u32,
            right: 0,
        });
        if end - start <= LEAF_SIZE {
            return index;
        }
        let centres = self.items[start..end].iter().fold(Aabb::EMPTY, |b, &i| {
            let c = boxes[i as usize].centre();
            b.union(Aabb { min: c, max: c })
        });
        let extent = centres.max - centres.min;
        let axis = if extent.x >= extent.y && extent.x >= extent.z {
            0
        } else if extent.y >= extent.z {
            1
        } else {
            2
        };
        let mid = (start + end) / 2;
        self.items[start..end].select_nth_unstable_by(mid - start, |&a, &b| {
            let ca = boxes[a as usize].centre().get(axis);
            let cb = boxes[b as usize].centre().get(axis);
            ca.total_cmp(&cb)
        });
        let left = self.build_node(boxes, start, mid);
        let right = self.build_node(boxes, mid, end);
        let node = &mut self.nodes[index as usize];
        node.first_or_left = left;
        node.right = right;
        node.count = 0;
        index
    }

    /// The closest hit along the ray in (`t_min`, `t_max`): `hit(item, t_max)` intersects one
    /// item and returns its (t, part) when closer than `t_max`. Returns (t, item, part).
    /// Children are visited nearer first, so far subtrees are mostly culled by `t_max`.
    #[inline]
    pub fn closest(
        &self,
        origin: V3,
        dir: V3,
        t_min: f32,
        mut t_max: f32,
        mut hit: impl FnMut(u32, f32) -> Option<(f32, u8)>,
    ) -> Option<(f32, u32, u8)> {
        let inv_dir = V3::new(1.0 / dir.x, 1.0 / dir.y, 1.0 / dir.z);
        let root = self.nodes.first()?;
        let root_entry = root.bounds.entry(origin, inv_dir, t_min, t_max)?;
        let mut best = None;
        // (node, entry t); the depth of a median-split tree over u32 items stays below 64.
        let mut stack = [(0u32, 0.0f32); 64];
        stack[0] = (0, root_entry);
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let (index, entry) = stack[top];
            if entry > t_max {
                continue;
            }
            let node = &self.nodes[index as usize];
            if node.count > 0 {
                let first = node.first_or_left as usize;
                for &item in &self.items[first..first + node.count as usize] {
                    if let Some((t, part)) = hit(item, t_max) {
                        t_max = t;
                        best = Some((t, item, part));
                    }
                }
                continue;
            }
            let (left, right) = (node.first_or_left, node.right);
            let enter = |child: u32| {
                self.nodes[child as usize]
                    .bounds
                    .entry(origin, inv_dir, t_min, t_max)
            };
            let mut children = [(left, enter(left)), (right, enter(right))];
            if let (Some(a), Some(b)) = (children[0].1, children[1].1) {
                if b < a {
                    children.swap(0, 1);
                }
            }
            // Push the farther child first so that the nearer one is popped next.
            for (child, child_entry) in [children[1], children[0]] {
                if let Some(t) = child_entry {
                    if top < stack.len() {
                        stack[top] = (child, t);
                        top += 1;
                    }
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box(x: f32) -> Aabb {
        Aabb {
            min: V3::new(x, -0.5, -0.5),
            max: V3::new(x + 1.0, 0.5, 0.5),
        }
    }

    #[test]
    fn closest_hit_matches_brute_force() {
        let boxes: Vec<Aabb> = (0..9).map(|i| unit_box(2.0 * i as f32)).collect();
        let bvh = Bvh::build(&boxes);
        let origin = V3::new(-5.0, 0.1, 0.2);
        let dir = V3::new(1.0, 0.0, 0.0);
        let inv = V3::new(1.0, f32::INFINITY, f32::INFINITY);
        let hit = bvh.closest(origin, dir, 0.0, 100.0, |i, t_max| {
            boxes[i as usize]
                .entry(origin, inv, 0.0, t_max)
                .map(|t| (t, 0))
        });
        assert_eq!(hit.map(|h| (h.0, h.1)), Some((5.0, 0)));
        let behind = bvh.closest(origin, -dir, 0.0, 100.0, |_, _| Some((1.0, 0)));
        assert!(behind.is_none());
        let too_short = bvh.closest(origin, dir, 0.0, 4.0, |_, _| Some((1.0, 0)));
        assert!(too_short.is_none());
    }
}
