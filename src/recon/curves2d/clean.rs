//! Cleaning of a parsing map before its boundaries are read: specks (tiny 4-connected regions of one
//! label) take the label most common around them.

// A parser's specks make short spurious boundaries on both sides of the speck; filling them is exact
// where it matters (no boundary of a real region moves), unlike a morphological opening, which also
// rounds every corner and thins narrow sleeves and straps.

/// Relabels every 4-connected region smaller than `min_px` pixels with the label most frequent on its
/// outer border (ties to the smaller label). One pass: a speck inside a speck is handled with its host.
pub(crate) fn remove_specks(labels: &mut [u8], w: usize, h: usize, min_px: usize) {
    if min_px <= 1 || labels.len() != w * h {
        return;
    }
    let mut seen = vec![false; w * h];
    let mut stack: Vec<usize> = Vec::new();
    let mut region: Vec<usize> = Vec::new();
    for start in 0..w * h {
        if seen[start] {
            continue;
        }
        let label = labels[start];
        seen[start] = true;
        stack.push(start);
        region.clear();
        while let Some(i) = stack.pop() {
            region.push(i);
            for j in neighbours4(i, w, h).into_iter().flatten() {
                if !seen[j] && labels[j] == label {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        if region.len() >= min_px {
            continue;
        }
        let mut counts = [0u32; 256];
        for &i in &region {
            for j in neighbours4(i, w, h).into_iter().flatten() {
                if labels[j] != label {
                    counts[labels[j] as usize] += 1;
                }
            }
        }
        let best = (0..256).max_by(|&a, &b| counts[a].cmp(&counts[b]).then(b.cmp(&a)));
        if let Some(b) = best
            && counts[b] > 0
        {
            for &i in &region {
                labels[i] = b as u8;
            }
        }
    }
}

/// The 4-neighbours of pixel `i` in a `w` by `h` row-major map, None past the border.
pub(crate) fn neighbours4(i: usize, w: usize, h: usize) -> [Option<usize>; 4] {
    let (x, y) = (i % w, i / w);
    [
        (x > 0).then(|| i - 1),
        (x + 1 < w).then(|| i + 1),
        (y > 0).then(|| i - w),
        (y + 1 < h).then(|| i + w),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specks_take_their_surroundings_and_large_regions_stay() {
        let (w, h) = (8, 6);
        let mut m = vec![4u8; w * h];
        for y in 3..6 {
            for x in 0..8 {
                m[y * w + x] = 6;
            }
        }
        m[w + 2] = 11; // one-pixel speck in the upper region
        m[4 * w + 6] = 4; // one-pixel speck in the lower region
        remove_specks(&mut m, w, h, 3);
        assert_eq!(m[w + 2], 4);
        assert_eq!(m[4 * w + 6], 6);
        assert_eq!(m.iter().filter(|&&l| l == 4).count(), 24);
        // A region at the threshold survives.
        let mut m2 = vec![0u8; w * h];
        m2[0] = 5;
        m2[1] = 5;
        m2[2] = 5;
        remove_specks(&mut m2, w, h, 3);
        assert_eq!(&m2[..3], &[5, 5, 5]);
    }

    #[test]
    fn a_map_of_one_label_is_untouched() {
        let mut m = vec![7u8; 12];
        remove_specks(&mut m, 4, 3, 50);
        assert!(m.iter().all(|&l| l == 7));
    }
}
