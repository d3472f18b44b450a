//! Y16 rows as V4L2 delivers them: de-striding and byte order. Pure, so
//! that it is tested without a device (none can exist on the build
//! machines: the kernel has no module support for vivid or v4l2loopback).

/// Copies `height` rows of `width` 16-bit pixels out of a buffer whose rows
/// are `stride` bytes apart (the `bytesperline` the driver returned, which
/// may exceed `2 × width`), into little-endian order. Returns false when the
/// buffer is too short or the stride too small.
pub fn destride(
    data: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    big_endian: bool,
    out: &mut Vec<u8>,
) -> bool {
    let row = width * 2;
    let stride = if stride == 0 { row } else { stride };
    if stride < row || data.len() < stride * height.saturating_sub(1) + row {
        return false;
    }
    out.clear();
    out.reserve(row * height);
    for y in 0..height {
        let r = &data[y * stride..y * stride + row];
        if big_endian {
            for p in r.chunks_exact(2) {
                out.push(p[1]);
                out.push(p[0]);
            }
        } else {
            out.extend_from_slice(r);
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strided_and_big_endian_rows() {
        // 2×2 pixels, stride 6 (2 bytes of padding per row).
        let data = [1, 0, 2, 0, 0xEE, 0xEE, 3, 0, 4, 0, 0xEE, 0xEE];
        let mut out = vec![];
        assert!(destride(&data, 2, 2, 6, false, &mut out));
        assert_eq!(out, [1, 0, 2, 0, 3, 0, 4, 0]);
        let be = [0, 1, 0, 2, 9, 9, 0, 3, 0, 4];
        assert!(destride(&be, 2, 2, 6, true, &mut out));
        assert_eq!(out, [1, 0, 2, 0, 3, 0, 4, 0]);
        assert!(
            !destride(&data[..9], 2, 2, 6, false, &mut out),
            "short buffer"
        );
        assert!(
            !destride(&data, 4, 2, 6, false, &mut out),
            "stride below a row"
        );
    }
}
