//! The brick pool's bookkeeping, without Vulkan: how a pyramid's bricks are numbered in the page
//! tables ([`PageLayout`]), what each page-table entry says, and which slot of the pool holds
//! which brick with least-recently-used eviction and pinned slots ([`SlotPool`]). The Vulkan side
//! (`paged.rs`) records against these; `glsl/paging.glsl` reads the same numbers.

use crate::volume::bricks::Region;

/// Interior voxels per brick side.
pub const BRICK: u32 = 32;
/// Voxels of apron on each side of a slot: two, so that the march's segments and their
/// gradient taps stay in one slot (`glsl/paging_march.glsl`).
pub const APRON: u32 = 2;
/// Texels per slot side: the brick and its apron on each side.
pub const SLOT: u32 = BRICK + 2 * APRON;
/// Voxels per cell side: a brick's eighth, the unpaged skipping's brick, judged on its own for
/// the march to skip (a resident entry's [`PAGE_CELL_SHIFT`] bits).
pub const CELL: u32 = BRICK / 2;
/// Levels the paging parameters hold at most (`MAX_LEVELS` in `glsl/paging.glsl`): a level-0
/// side of 2^20 voxels.
pub const MAX_LEVELS: usize = 16;
/// Page-table entry: the brick is not resident.
pub const PAGE_MISSING: u32 = 0;
/// Page-table entry: no sample in the brick can add anything; nothing to fetch.
pub const PAGE_EMPTY: u32 = 1;
/// Page-table entry of the brick in slot `s`: `s + PAGE_FIRST_SLOT`.
pub const PAGE_FIRST_SLOT: u32 = 2;
/// With a slot's entry: no sample in the brick adds anything, but gradient taps from the
/// bricks beside it read its voxels (the march skips its samples; its slot stays).
pub const PAGE_SKIP: u32 = 0x8000_0000;
/// With a slot's entry, from this bit on: bit `x + 2 y + 4 z` set where cell (x, y, z) of the
/// brick may add something (the march skips the others). The slot number sits below.
pub const PAGE_CELL_SHIFT: u32 = 23;

/// One level's place in the page tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LevelPages {
    /// Voxels per axis.
    pub dims: [u32; 3],
    /// Bricks per axis.
    pub grid: [u32; 3],
    /// Its first page-table entry.
    pub first: u32,
}

/// The page tables' layout: every level's bricks, x fastest, level after level.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PageLayout {
    /// Level 0 first.
    pub levels: Vec<LevelPages>,
    /// Entries over all levels.
    pub entries: u32,
}

impl PageLayout {
    /// The layout of levels of `dims` (level 0 first), or `None` when there are more than
    /// [`MAX_LEVELS`] or more bricks than a u32 counts.
    pub fn new(dims: &[[u32; 3]]) -> Option<PageLayout> {
        if dims.is_empty() || dims.len() > MAX_LEVELS {
            return None;
        }
        let mut levels = Vec::with_capacity(dims.len());
        let mut first = 0u64;
        for &d in dims {
            let grid = d.map(|n| n.div_ceil(BRICK).max(1));
            levels.push(LevelPages {
                dims: d,
                grid,
                first: u32::try_from(first).ok()?,
            });
            first += grid.iter().map(|&g| u64::from(g)).product::<u64>();
        }
        Some(PageLayout {
            levels,
            entries: u32::try_from(first).ok()?,
        })
    }

    /// The page-table index of brick `b` of level `level`.
    pub fn index(&self, level: u32, b: [u32; 3]) -> u32 {
        let l = &self.levels[level as usize];
        l.first + b[0] + l.grid[0] * (b[1] + l.grid[1] * b[2])
    }

    /// The level and brick of page-table index `index`, or `None` past the last.
    pub fn brick(&self, index: u32) -> Option<(u32, [u32; 3])> {
        let level = self.levels.iter().rposition(|l| l.first <= index)?;
        let l = &self.levels[level];
        let i = index - l.first;
        let [gx, gy, gz] = l.grid;
        (i < gx * gy * gz).then(|| (level as u32, [i % gx, (i / gx) % gy, i / (gx * gy)]))
    }

    /// The box a slot holds for page-table index `index`: the brick and its apron, from voxel
    /// `32 b - 2` (clamped to the level's edge by the source's read).
    pub fn region(&self, index: u32) -> Option<Region> {
        let (level, b) = self.brick(index)?;
        Some(Region {
            level,
            origin: b.map(|v| i64::from(v) * i64::from(BRICK) - i64::from(APRON)),
            size: [SLOT; 3],
        })
    }

    /// The page-table indices of every brick of `level`.
    pub fn level_indices(&self, level: u32) -> std::ops::Range<u32> {
        let l = &self.levels[level as usize];
        let count = l.grid.iter().product::<u32>();
        l.first..l.first + count
    }
}

/// Which brick each slot of the pool holds, and when it was last read.
#[derive(Clone, Debug)]
pub struct SlotPool {
    /// Per slot, the page-table index of the brick it holds.
    owner: Vec<Option<u32>>,
    /// Per slot, the last pass that read it (or that placed its brick).
    last_used: Vec<u32>,
    /// Per slot, never evicted (the coarsest level).
    pinned: Vec<bool>,
    /// Per page-table index with a slot, the slot.
    resident: std::collections::HashMap<u32, u32>,
}

/// Where [`SlotPool::place`] put a brick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Placement {
    /// The brick's page-table index.
    pub brick: u32,
    /// Its slot.
    pub slot: u32,
    /// The brick that held the slot before, now not resident.
    pub evicted: Option<u32>,
}

impl SlotPool {
    /// A pool of `slots` empty slots.
    pub fn new(slots: u32) -> SlotPool {
        let n = slots as usize;
        SlotPool {
            owner: vec![None; n],
            last_used: vec![0; n],
            pinned: vec![false; n],
            resident: std::collections::HashMap::new(),
        }
    }

    /// Slots in the pool.
    pub fn slots(&self) -> u32 {
        self.owner.len() as u32
    }

    /// Slots holding a brick.
    pub fn occupied(&self) -> usize {
        self.resident.len()
    }

    /// Slots pinned.
    pub fn pinned(&self) -> usize {
        self.pinned.iter().filter(|&&p| p).count()
    }

    /// The slot holding brick `brick`, if resident.
    pub fn slot_of(&self, brick: u32) -> Option<u32> {
        self.resident.get(&brick).copied()
    }

    /// The page-table index of the brick slot `slot` holds.
    pub fn brick_in(&self, slot: u32) -> Option<u32> {
        self.owner.get(slot as usize).copied().flatten()
    }

    /// Records that slot `slot` was read in pass `pass`.
    pub fn mark_used(&mut self, slot: u32, pass: u32) {
        if let Some(u) = self.last_used.get_mut(slot as usize) {
            *u = (*u).max(pass);
        }
    }

    /// Gives slots to `bricks` (not resident; in the order given), in pass `pass`: free slots
    /// first, then those of unpinned bricks least recently used, never one placed by this call
    /// nor one holding a brick of `keep`. Bricks past what the pool can take are left out (the
    /// caller asks again later). `pin` pins the slots given.
    pub fn place(
        &mut self,
        bricks: &[u32],
        pass: u32,
        pin: bool,
        keep: &std::collections::HashSet<u32>,
    ) -> Vec<Placement> {
        let mut free: Vec<u32> = (0..self.slots())
            .filter(|&s| self.owner[s as usize].is_none())
            .collect();
        free.reverse(); // popped from the end: lowest slots first
        let mut victims: Vec<u32> = (0..self.slots())
            .filter(|&s| {
                self.owner[s as usize].is_some_and(|b| !keep.contains(&b))
                    && !self.pinned[s as usize]
            })
            .collect();
        // Least recently used last, to pop (ties: the lower slot goes first).
        victims.sort_by_key(|&s| (std::cmp::Reverse(self.last_used[s as usize]), s));
        let mut out = Vec::new();
        for &brick in bricks {
            if self.resident.contains_key(&brick) {
                continue;
            }
            let Some(slot) = free.pop().or_else(|| victims.pop()) else {
                break;
            };
            let evicted = self.owner[slot as usize].take();
            if let Some(e) = evicted {
                self.resident.remove(&e);
            }
            self.owner[slot as usize] = Some(brick);
            self.last_used[slot as usize] = pass;
            self.pinned[slot as usize] = pin;
            self.resident.insert(brick, slot);
            out.push(Placement {
                brick,
                slot,
                evicted,
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indices_run_level_after_level_and_back() {
        let layout = PageLayout::new(&[[70, 33, 32], [35, 17, 16], [18, 9, 8]]).unwrap();
        assert_eq!(layout.levels[0].grid, [3, 2, 1]);
        assert_eq!(layout.levels[1].first, 6);
        assert_eq!(layout.levels[2].first, 8);
        assert_eq!(layout.entries, 9);
        for i in 0..layout.entries {
            let (level, b) = layout.brick(i).unwrap();
            assert_eq!(layout.index(level, b), i);
        }
        assert_eq!(layout.brick(4), Some((0, [1, 1, 0])));
        assert_eq!(layout.brick(9), None);
        let r = layout.region(4).unwrap();
        assert_eq!((r.level, r.origin, r.size), (0, [30, 30, -2], [36; 3]));
        assert_eq!(layout.level_indices(1), 6..8);
    }

    #[test]
    fn eviction_takes_the_least_recently_used_unpinned_slot() {
        let mut pool = SlotPool::new(3);
        let none = std::collections::HashSet::new();
        let p = pool.place(&[100], 0, true, &none);
        assert_eq!(p[0].slot, 0);
        pool.place(&[1, 2], 1, false, &none);
        pool.mark_used(1, 5); // brick 1 read in pass 5, brick 2 last placed in pass 1
        let p = pool.place(&[3], 6, false, &none);
        assert_eq!(
            p,
            vec![Placement {
                brick: 3,
                slot: 2,
                evicted: Some(2)
            }]
        );
        assert_eq!(pool.slot_of(2), None);
        // Brick 3 was placed this pass: next the older brick 1 goes, never the pinned one.
        let p = pool.place(&[4, 5, 6], 6, false, &none);
        assert_eq!(p.len(), 2, "{p:?}");
        assert_eq!(p[0].evicted, Some(1));
        assert_eq!(p[1].evicted, Some(3));
        // A kept brick's slot is not taken.
        let keep = [4].into_iter().collect();
        let p = pool.place(&[7], 7, false, &keep);
        assert_eq!(p[0].evicted, Some(5));
        assert_eq!(pool.slot_of(100), Some(0));
        assert_eq!(pool.occupied(), 3);
        assert_eq!(pool.pinned(), 1);
    }
}
