//! Connected regions of a segmenter's label map: the PPM's `S_r`.
//!
//! A label map is mostly long runs of one label along each row, so the
//! regions are found on runs rather than cells: each row is cut into runs,
//! runs that touch a run of the same label in the row above are joined
//! (union–find), and cells are handed to their region in scan order. This
//! costs a few comparisons per cell, where a flood fill pushes and pops each
//! one; the regions, their order and their cells come out the same.

use saccade_components::scene::Label;

/// Marks a cell outside the reachable set in `cell_of`.
pub const UNREACHABLE: u32 = u32::MAX;

/// The 4-connected regions of equal label over the reachable cells
/// (`cell_of[i] != UNREACHABLE`), in scan order of each region's first
/// cell; each region lists its cells' `cell_of` numbers in increasing order.
pub fn connected_regions(
    labels: &[Label],
    cols: usize,
    rows: usize,
    cell_of: &[u32],
) -> Vec<(Label, Vec<u32>)> {
    let runs = row_runs(labels, cols, rows, cell_of);
    let mut parent: Vec<u32> = (0..runs.len() as u32).collect();
    // Join each run to the same-label runs of the row above that share a column.
    let mut above = 0..0;
    let mut row_start = 0;
    while row_start < runs.len() {
        let row = runs[row_start].row;
        let mut row_end = row_start;
        while row_end < runs.len() && runs[row_end].row == row {
            row_end += 1;
        }
        if above.end > above.start && runs[above.start].row + 1 == row {
            let mut a = above.start;
            for b in row_start..row_end {
                while a < above.end && runs[a].end <= runs[b].start {
                    a += 1;
                }
                let mut k = a;
                while k < above.end && runs[k].start < runs[b].end {
                    if runs[k].label == runs[b].label {
                        union(&mut parent, k as u32, b as u32);
                    }
                    k += 1;
                }
            }
        }
        above = row_start..row_end;
        row_start = row_end;
    }
    let mut region_of_root = vec![u32::MAX; runs.len()];
    let mut out: Vec<(Label, Vec<u32>)> = Vec::new();
    for (i, run) in runs.iter().enumerate() {
        let root = find(&mut parent, i as u32) as usize;
        if region_of_root[root] == u32::MAX {
            region_of_root[root] = out.len() as u32;
            out.push((run.label, Vec::new()));
        }
        let cells = &mut out[region_of_root[root] as usize].1;
        let base = run.row * cols;
        cells.extend(cell_of[base + run.start..base + run.end].iter().copied());
    }
    out
}

/// A maximal span `start..end` of one row's reachable cells of one label.
#[derive(Clone, Copy, Debug)]
struct Run {
    row: usize,
    start: usize,
    end: usize,
    label: Label,
}

fn row_runs(labels: &[Label], cols: usize, rows: usize, cell_of: &[u32]) -> Vec<Run> {
    let mut runs = Vec::new();
    for row in 0..rows {
        let base = row * cols;
        let mut col = 0;
        while col < cols {
            if cell_of[base + col] == UNREACHABLE {
                col += 1;
                continue;
            }
            let label = labels[base + col];
            let start = col;
            while col < cols && cell_of[base + col] != UNREACHABLE && labels[base + col] == label {
                col += 1;
            }
            runs.push(Run {
                row,
                start,
                end: col,
                label,
            });
        }
    }
    runs
}

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let up = parent[parent[i as usize] as usize];
        parent[i as usize] = up;
        i = up;
    }
    i
}

/// Joins two sets under the smaller root, so the result does not depend on
/// the order of the joins.
fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    let (lo, hi) = (ra.min(rb), ra.max(rb));
    parent[hi as usize] = lo;
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The plain flood fill the run-based labelling replaces.
    fn flood_fill(
        labels: &[Label],
        cols: usize,
        rows: usize,
        cell_of: &[u32],
    ) -> Vec<(Label, Vec<u32>)> {
        let mut seen = vec![false; cols * rows];
        let mut out = Vec::new();
        for start in 0..cols * rows {
            if seen[start] || cell_of[start] == UNREACHABLE {
                continue;
            }
            let label = labels[start];
            let mut cells = Vec::new();
            let mut stack = vec![start];
            seen[start] = true;
            while let Some(i) = stack.pop() {
                cells.push(cell_of[i]);
                let (c, r) = (i % cols, i / cols);
                let mut near = Vec::new();
                if c > 0 {
                    near.push(i - 1);
                }
                if c + 1 < cols {
                    near.push(i + 1);
                }
                if r > 0 {
                    near.push(i - cols);
                }
                if r + 1 < rows {
                    near.push(i + cols);
                }
                for j in near {
                    if !seen[j] && cell_of[j] != UNREACHABLE && labels[j] == label {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
            cells.sort_unstable();
            out.push((label, cells));
        }
        out
    }

    fn numbering(reachable: &[bool]) -> Vec<u32> {
        let mut next = 0;
        reachable
            .iter()
            .map(|&r| {
                if r {
                    next += 1;
                    next - 1
                } else {
                    UNREACHABLE
                }
            })
            .collect()
    }

    #[test]
    fn a_u_shape_is_one_region_and_its_inside_another() {
        // 5 × 3:  R R R R R      The road's two arms join along the
        //         R G G G R      bottom row, so it is one region; the
        //         R R R R R      grass inside is the second, met later.
        let (r, g) = (Label::Road, Label::Grass);
        let labels = [r, r, r, r, r, r, g, g, g, r, r, r, r, r, r];
        let cell_of: Vec<u32> = (0..15).collect();
        let regions = connected_regions(&labels, 5, 3, &cell_of);
        assert_eq!(regions.len(), 2);
        assert_eq!(regions[0].0, r);
        assert_eq!(regions[0].1.len(), 12);
        assert_eq!(regions[1], (g, vec![6, 7, 8]));
    }

    #[test]
    fn unreachable_cells_cut_regions_apart() {
        // One row of road with its middle cell outside the field.
        let labels = [Label::Road; 3];
        let cell_of = [0, UNREACHABLE, 1];
        let regions = connected_regions(&labels, 3, 1, &cell_of);
        assert_eq!(
            regions,
            vec![(Label::Road, vec![0]), (Label::Road, vec![1])]
        );
    }

    #[test]
    fn runs_give_what_a_flood_fill_gives() {
        let palette = [Label::Road, Label::Grass, Label::Tree];
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..50 {
            let (cols, rows) = (rng.random_range(1..30), rng.random_range(1..20));
            // Blocky maps, like a segmentation, with scattered holes.
            let labels: Vec<Label> = (0..cols * rows)
                .map(|i| {
                    let (c, r) = (i % cols, i / cols);
                    let noise = rng.random_range(0..6) == 0;
                    let k = if noise {
                        rng.random_range(0..3)
                    } else {
                        (c / 4 + r / 3) % 3
                    };
                    palette[k]
                })
                .collect();
            let reachable: Vec<bool> = (0..cols * rows)
                .map(|_| rng.random_range(0..8) != 0)
                .collect();
            let cell_of = numbering(&reachable);
            assert_eq!(
                connected_regions(&labels, cols, rows, &cell_of),
                flood_fill(&labels, cols, rows, &cell_of)
            );
        }
    }
}
