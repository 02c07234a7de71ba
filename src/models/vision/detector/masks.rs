//! Binary masks for the built-in detector: a box filter (erosion and
//! dilation from one running sum), closing small gaps, and connected blobs.

/// Separable square dilation (any set) or erosion (all set) of radius `r`,
/// the window clipped at the edges; running counts make it O(1) a pixel.
pub(super) fn box_filter(src: &[bool], w: usize, h: usize, r: usize, dilate: bool) -> Vec<bool> {
    let pass = |src: &[bool], stride: usize, step: usize, len: usize, lines: usize| {
        let mut out = vec![false; src.len()];
        for line in 0..lines {
            let at = |k: usize| line * stride + k * step;
            let mut count = 0usize;
            // Window [k − r, k + r]; prime with [0, r).
            for j in 0..r.min(len) {
                count += src[at(j)] as usize;
            }
            for k in 0..len {
                if k + r < len {
                    count += src[at(k + r)] as usize;
                }
                if k > r {
                    count -= src[at(k - r - 1)] as usize;
                }
                let size = (k + r).min(len - 1) - k.saturating_sub(r) + 1;
                out[at(k)] = if dilate { count > 0 } else { count == size };
            }
        }
        out
    };
    let rows = pass(src, w, 1, w, h);
    pass(&rows, 1, w, h, w)
}

/// Morphological closing (3×3 dilate then erode) of the non-background mask.
pub(super) fn close(on: &[bool], w: usize, h: usize) -> Vec<bool> {
    let dilated = morph(on, w, h, true);
    morph(&dilated, w, h, false)
}

pub(super) fn morph(src: &[bool], w: usize, h: usize, dilate: bool) -> Vec<bool> {
    box_filter(src, w, h, 1, dilate)
}

/// Connected blobs (8-connected) of a mask, as lists of pixel indices.
pub(super) fn blobs(on: &[bool], w: usize, h: usize, min_size: usize) -> Vec<Vec<usize>> {
    let mut seen = vec![false; w * h];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..w * h {
        if seen[start] || !on[start] {
            continue;
        }
        let mut pts = Vec::new();
        seen[start] = true;
        stack.push(start);
        while let Some(i) = stack.pop() {
            pts.push(i);
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx as usize >= w || ny as usize >= h {
                        continue;
                    }
                    let j = ny as usize * w + nx as usize;
                    if on[j] && !seen[j] {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        if pts.len() >= min_size {
            out.push(pts);
        }
    }
    out
}
