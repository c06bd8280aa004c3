//! The communication graph Ḡ: who hears whom among the followers (a_ij) and
//! who hears the leader (c_i), with generated families for scaling up.

use serde::{Deserialize, Serialize};

/// A follower id as users write it (1, 2, …; the leader is 0).
pub type FollowerId = u32;

/// The graph over followers in id order. Index `i` is the i-th follower by id.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Topology {
    ids: Vec<FollowerId>,
    /// `hears[i]`: indices of the followers i hears (a_ij = 1), ascending.
    hears: Vec<Vec<usize>>,
    /// `pinned[i]`: c_i = 1.
    pinned: Vec<bool>,
}

/// A family of graphs generated for `n` followers with ids 1..=n.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    /// i hears i−1 and i+1 modulo n (i−1 only when directed).
    Ring,
    /// i hears i−1 and i+1 where they exist (i−1 only when directed).
    Line,
    /// Follower 1 is the hub: every other follower hears 1, and 1 hears all
    /// of them (unless directed).
    Star,
    /// Everyone hears everyone.
    Complete,
}

impl Family {
    /// Parses a family name as written in scenario files.
    pub fn by_name(name: &str) -> Option<Self> {
        Some(match name {
            "ring" => Self::Ring,
            "line" => Self::Line,
            "star" => Self::Star,
            "complete" => Self::Complete,
            _ => return None,
        })
    }

    /// For follower `id` of `1..=n`, the ids it hears.
    pub fn hears(self, id: FollowerId, n: FollowerId, directed: bool) -> Vec<FollowerId> {
        let mut out = Vec::new();
        let prev = if id == 1 { n } else { id - 1 };
        let next = if id == n { 1 } else { id + 1 };
        match self {
            Self::Ring => {
                out.push(prev);
                if !directed {
                    out.push(next);
                }
            }
            Self::Line => {
                if id > 1 {
                    out.push(id - 1);
                }
                if !directed && id < n {
                    out.push(id + 1);
                }
            }
            Self::Star => {
                if id != 1 {
                    out.push(1);
                } else if !directed {
                    out.extend(2..=n);
                }
            }
            Self::Complete => out.extend((1..=n).filter(|&j| j != id)),
        }
        out.retain(|&j| j != id);
        out.sort_unstable();
        out.dedup();
        out
    }
}

/// Where one value of a delivery comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// The follower of this index.
    Follower(usize),
    /// The leader.
    Leader,
}

/// What reached follower i at step k: one entry per follower it hears
/// (ascending id; `None` when the link was cut), and the leader's value if it
/// is pinned.
#[derive(Debug, Clone, Copy)]
pub struct Delivery<'a> {
    /// ỹ_j(k) (or y_j(k), single-layer) of the followers i hears.
    pub neighbours: &'a [Option<f64>],
    /// y_0(k), when delivered (always `None` for an unpinned follower).
    pub leader: Option<f64>,
}

impl Topology {
    /// Builds the graph. `ids` must be sorted and unique and every id in
    /// `hears` must be one of them (scenario validation ensures both).
    pub fn new(ids: Vec<FollowerId>, hears: &[Vec<FollowerId>], pinned: &[FollowerId]) -> Self {
        debug_assert!(ids.windows(2).all(|w| w[0] < w[1]));
        let index = |id: FollowerId| ids.binary_search(&id).expect("validated id");
        let mut h: Vec<Vec<usize>> = hears.iter().map(|js| js.iter().map(|&j| index(j)).collect()).collect();
        // A list per follower, also when validation failed before the
        // lists were read (its other checks still look at the graph).
        h.resize(ids.len(), Vec::new());
        for list in &mut h {
            list.sort_unstable();
            list.dedup();
        }
        let mut p = vec![false; ids.len()];
        for &id in pinned {
            p[index(id)] = true;
        }
        Self { ids, hears: h, pinned: p }
    }

    /// Number of followers N.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether there are no followers.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Follower ids in index order.
    pub fn ids(&self) -> &[FollowerId] {
        &self.ids
    }

    /// Index of follower `id`.
    pub fn index_of(&self, id: FollowerId) -> Option<usize> {
        self.ids.binary_search(&id).ok()
    }

    /// Indices of the followers that follower `i` hears, ascending.
    pub fn hears(&self, i: usize) -> &[usize] {
        &self.hears[i]
    }

    /// c_i: whether follower `i` hears the leader.
    pub fn pinned(&self, i: usize) -> bool {
        self.pinned[i]
    }

    /// Where the values of follower `i`'s delivery come from, in the
    /// delivery's order: the followers it hears by ascending id, then the
    /// leader if it is pinned. This is the one place the layout is written;
    /// the adversary builds deliveries by it and [`Topology::delivery`]
    /// splits them.
    pub fn links_into(&self, i: usize) -> impl Iterator<Item = Source> + '_ {
        self.hears[i].iter().map(|&j| Source::Follower(j)).chain(self.pinned[i].then_some(Source::Leader))
    }

    /// Follower `i`'s delivery `heard`, laid out as [`Topology::links_into`],
    /// as the values of its neighbours and the leader's. `None` when `heard`
    /// does not have one entry per link.
    pub fn delivery<'a>(&self, i: usize, heard: &'a [Option<f64>]) -> Option<Delivery<'a>> {
        let n = self.hears[i].len();
        if heard.len() != self.in_degree(i) {
            return None;
        }
        Some(Delivery { neighbours: &heard[..n], leader: if self.pinned[i] { heard[n] } else { None } })
    }

    /// Σ_j a_ij + c_i, the in-degree of follower `i` in Ḡ.
    pub fn in_degree(&self, i: usize) -> usize {
        self.hears[i].len() + usize::from(self.pinned[i])
    }

    /// max_i (Σ_j a_ij + c_i), as in Theorem 1.
    pub fn max_in_degree(&self) -> usize {
        (0..self.len()).map(|i| self.in_degree(i)).max().unwrap_or(0)
    }

    /// Ids of followers that no path from the leader reaches (Assumption 1
    /// fails for them). Information flows from j to i when i hears j.
    pub fn unreachable(&self) -> Vec<FollowerId> {
        let n = self.len();
        let mut reached: Vec<bool> = self.pinned.clone();
        let mut changed = true;
        while changed {
            changed = false;
            for i in 0..n {
                if !reached[i] && self.hears[i].iter().any(|&j| reached[j]) {
                    reached[i] = true;
                    changed = true;
                }
            }
        }
        (0..n).filter(|&i| !reached[i]).map(|i| self.ids[i]).collect()
    }

    /// The explicit `hears` lists by id, for writing a resolved scenario.
    pub fn hears_by_id(&self) -> Vec<(FollowerId, Vec<FollowerId>)> {
        (0..self.len()).map(|i| (self.ids[i], self.hears[i].iter().map(|&j| self.ids[j]).collect())).collect()
    }

    /// Ids of the pinned followers.
    pub fn pinned_ids(&self) -> Vec<FollowerId> {
        (0..self.len()).filter(|&i| self.pinned[i]).map(|i| self.ids[i]).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Topology {
        Topology::new(vec![1, 2, 3, 4], &[vec![4], vec![1, 3], vec![2], vec![1, 3]], &[1, 3])
    }

    /// Guards the paper's Laplacian: L = [[1,0,0,-1],[-1,2,-1,0],[0,-1,1,0],[-1,0,-1,2]], C = diag(1,0,1,0).
    #[test]
    fn paper_graph_matches_its_laplacian() {
        let t = paper();
        assert_eq!(t.hears(0), &[3]);
        assert_eq!(t.hears(1), &[0, 2]);
        assert_eq!(t.hears(2), &[1]);
        assert_eq!(t.hears(3), &[0, 2]);
        assert_eq!((0..4).map(|i| t.pinned(i)).collect::<Vec<_>>(), [true, false, true, false]);
        assert_eq!(t.max_in_degree(), 2);
        assert!(t.unreachable().is_empty());
    }

    /// Guards Assumption 1's check: a follower with no path from the leader is found.
    #[test]
    fn unreachable_followers_are_found() {
        // 3 and 4 hear only each other; nobody pinned reaches them.
        let t = Topology::new(vec![1, 2, 3, 4], &[vec![], vec![1], vec![4], vec![3]], &[1]);
        assert_eq!(t.unreachable(), vec![3, 4]);
    }

    /// Guards the generated families' edges.
    #[test]
    fn families() {
        assert_eq!(Family::Ring.hears(1, 5, false), vec![2, 5]);
        assert_eq!(Family::Ring.hears(1, 5, true), vec![5]);
        assert_eq!(Family::Line.hears(1, 5, false), vec![2]);
        assert_eq!(Family::Line.hears(3, 5, true), vec![2]);
        assert_eq!(Family::Star.hears(1, 4, false), vec![2, 3, 4]);
        assert_eq!(Family::Star.hears(3, 4, false), vec![1]);
        assert_eq!(Family::Complete.hears(2, 3, false), vec![1, 3]);
        assert_eq!(Family::Ring.hears(1, 2, false), vec![2], "two-follower ring has one neighbour");
        assert_eq!(Family::Ring.hears(1, 1, false), Vec::<u32>::new());
    }
}
