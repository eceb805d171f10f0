//! One-byte masks worked on in Rust, each as the OpenCV call it replaces gives it, byte for
//! byte: on the frame path every OpenCV call allocates (the binding boxes each array
//! argument; a morphology builds its filter engine), and these are a frame's simplest.

use opencv::core::{self, CV_8UC1, Mat, MatTraitConst, MatTraitConstManual, MatTraitManual, Size};

/// `out` made a continuous one-byte image of `size` ([`crate::hs::ensure`]: allocated only
/// when it is not one already).
pub fn ensure(out: &mut Mat, size: Size) -> opencv::Result<()> {
    crate::hs::ensure(out, size.height, size.width, CV_8UC1)
}

/// The bytes of a continuous one-byte image, refused by name otherwise.
fn bytes(image: &Mat) -> opencv::Result<&[u8]> {
    if image.typ() != CV_8UC1 {
        return Err(opencv::Error::new(
            core::StsUnsupportedFormat,
            format!("a mask of type {} (one byte a pixel expected)", image.typ()),
        ));
    }
    image.data_bytes()
}

fn same_size(a: &Mat, b: &Mat) -> opencv::Result<Size> {
    let size = a.size()?;
    if b.size()? != size {
        return Err(opencv::Error::new(
            core::StsUnmatchedSizes,
            format!("masks of sizes {:?} and {:?}", size, b.size()?),
        ));
    }
    Ok(size)
}

/// The pixels set (not zero), as `core::count_non_zero`.
pub fn count_set(image: &Mat) -> opencv::Result<usize> {
    Ok(count_non_zero(bytes(image)?))
}

/// `out` = `a` AND `b`, as `core::bitwise_and` without a mask.
pub fn and(a: &Mat, b: &Mat, out: &mut Mat) -> opencv::Result<()> {
    combine(a, b, out, |a, b| a & b)
}

/// `out` = `a` AND NOT `b`, as `core::bitwise_not` of `b` then `core::bitwise_and`.
pub fn and_not(a: &Mat, b: &Mat, out: &mut Mat) -> opencv::Result<()> {
    combine(a, b, out, |a, b| a & !b)
}

fn combine(a: &Mat, b: &Mat, out: &mut Mat, f: impl Fn(u8, u8) -> u8) -> opencv::Result<()> {
    let size = same_size(a, b)?;
    ensure(out, size)?;
    for ((o, &a), &b) in out
        .data_bytes_mut()?
        .iter_mut()
        .zip(bytes(a)?)
        .zip(bytes(b)?)
    {
        *o = f(a, b);
    }
    Ok(())
}

/// `out` a copy of `src`, as `Mat::copy_to`.
pub fn copy(src: &Mat, out: &mut Mat) -> opencv::Result<()> {
    ensure(out, src.size()?)?;
    out.data_bytes_mut()?.copy_from_slice(bytes(src)?);
    Ok(())
}

/// `src` resized to `size` by taking the nearest pixel, as `imgproc::resize` with
/// `INTER_NEAREST` takes it: column `floor(x * w / W)` of a source `w` wide for `W`, the
/// ratio worked out as OpenCV does (`1 / (W / w)` in `f64`), clipped to the last column; rows
/// alike. `columns` holds the columns taken.
pub fn resize_nearest(
    src: &Mat,
    size: Size,
    columns: &mut Vec<usize>,
    out: &mut Mat,
) -> opencv::Result<()> {
    let from = src.size()?;
    if from.width <= 0 || from.height <= 0 || size.width <= 0 || size.height <= 0 {
        return Err(opencv::Error::new(
            core::StsBadSize,
            format!("a resize from {from:?} to {size:?}"),
        ));
    }
    let src = bytes(src)?;
    ensure(out, size)?;
    let step = |to: i32, from: i32| 1.0 / (f64::from(to) / f64::from(from));
    let (fx, fy) = (step(size.width, from.width), step(size.height, from.height));
    let taken = |i: i32, f: f64, last: i32| ((f64::from(i) * f).floor() as i32).min(last) as usize;
    columns.clear();
    columns.extend((0..size.width).map(|x| taken(x, fx, from.width - 1)));
    let (cols, width) = (from.width as usize, size.width as usize);
    for (y, row) in out.data_bytes_mut()?.chunks_exact_mut(width).enumerate() {
        let sy = taken(y as i32, fy, from.height - 1);
        let line = &src[sy * cols..(sy + 1) * cols];
        for (o, &x) in row.iter_mut().zip(columns.iter()) {
            *o = line[x];
        }
    }
    Ok(())
}

/// `src` (one byte a pixel, `cols` wide) opened by a 3x3 square into `out`: eroded (each
/// pixel the least of the square about it) and then dilated (the greatest), the square
/// clipped at the image's edges, as `imgproc::morphology_ex` with `MORPH_OPEN`, a 3x3
/// `MORPH_RECT` kernel and the default border (beyond the edge counts as set for the erosion
/// and as unset for the dilation). `scratch` holds the passes between.
pub fn open3x3(src: &[u8], cols: usize, scratch: &mut Vec<u8>, out: &mut Vec<u8>) {
    out.clear();
    out.resize(src.len(), 0);
    scratch.clear();
    scratch.resize(src.len(), 0);
    if cols == 0 {
        return;
    }
    // The erosion: along the rows into `out`, down the columns into `scratch`; the
    // dilation: along the rows into `out`, down the columns into `scratch`, then `out`.
    along_rows(src, cols, out, u8::min);
    down_columns(out, cols, scratch, u8::min);
    along_rows(scratch, cols, out, u8::max);
    std::mem::swap(scratch, out);
    down_columns(scratch, cols, out, u8::max);
}

/// Each pixel of each row `f` of itself and its two neighbours in the row (one at the ends).
fn along_rows(src: &[u8], cols: usize, out: &mut [u8], f: impl Fn(u8, u8) -> u8 + Copy) {
    for (row, dst) in src.chunks_exact(cols).zip(out.chunks_exact_mut(cols)) {
        let n = row.len();
        if n == 1 {
            dst[0] = row[0];
            continue;
        }
        dst[0] = f(row[0], row[1]);
        dst[n - 1] = f(row[n - 2], row[n - 1]);
        // Indexed slices of one length: a loop the compiler vectorises.
        let (inner, left, mid, right) =
            (&mut dst[1..n - 1], &row[..n - 2], &row[1..n - 1], &row[2..]);
        for x in 0..inner.len() {
            inner[x] = f(f(left[x], mid[x]), right[x]);
        }
    }
}

/// Each pixel `f` of itself and the pixels above and below it (one at the top and bottom).
fn down_columns(src: &[u8], cols: usize, out: &mut [u8], f: impl Fn(u8, u8) -> u8 + Copy) {
    let rows = src.len() / cols;
    let row = |y: usize| &src[y * cols..(y + 1) * cols];
    for (y, dst) in out.chunks_exact_mut(cols).enumerate() {
        let (above, here, below) = (row(y.saturating_sub(1)), row(y), row((y + 1).min(rows - 1)));
        for x in 0..cols {
            dst[x] = f(f(above[x], here[x]), below[x]);
        }
    }
}

/// The bytes of `bytes` not zero, counted in a byte per run of 255 (which cannot overflow
/// it): a loop the compiler vectorises, where a plain `filter().count()` goes a byte at a
/// time (43 us a 480x270 mask against 6 here).
fn count_non_zero(bytes: &[u8]) -> usize {
    bytes
        .chunks(255)
        .map(|run| {
            let set = run
                .iter()
                .fold(0u8, |n, &p| n.wrapping_add(u8::from(p != 0)));
            usize::from(set)
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Point, Scalar};
    use opencv::imgproc;
    use rand::{Rng, SeedableRng};

    /// A seeded mask of blobs and speckle, `rows` x `cols`, 0 or 255 (or any byte).
    fn mask(rows: i32, cols: i32, seed: u64, any_byte: bool) -> Mat {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut m = Mat::new_rows_cols_with_default(rows, cols, CV_8UC1, Scalar::all(0.0)).unwrap();
        let density = rng.gen_range(0.05..0.95);
        for p in m.data_bytes_mut().unwrap() {
            *p = if any_byte {
                rng.r#gen()
            } else if rng.gen_bool(density) {
                255
            } else {
                0
            };
        }
        m
    }

    #[test]
    fn the_opening_is_opencvs_byte_for_byte() {
        let kernel = imgproc::get_structuring_element(
            imgproc::MORPH_RECT,
            Size::new(3, 3),
            Point::new(-1, -1),
        )
        .unwrap();
        let (mut scratch, mut out) = (Vec::new(), Vec::new());
        for seed in 0..300u64 {
            let (rows, cols) = (1 + (seed % 23) as i32, 1 + (seed * 7 % 41) as i32);
            let src = mask(rows, cols, seed, seed % 3 == 0);
            let mut want = Mat::default();
            imgproc::morphology_ex(
                &src,
                &mut want,
                imgproc::MORPH_OPEN,
                &kernel,
                Point::new(-1, -1),
                1,
                core::BORDER_CONSTANT,
                imgproc::morphology_default_border_value().unwrap(),
            )
            .unwrap();
            open3x3(
                src.data_bytes().unwrap(),
                cols as usize,
                &mut scratch,
                &mut out,
            );
            assert_eq!(
                out,
                want.data_bytes().unwrap(),
                "seed {seed}, {rows}x{cols}"
            );
        }
    }

    #[test]
    fn the_opening_removes_a_line_one_pixel_wide_and_keeps_a_square() {
        let (rows, cols) = (12usize, 12usize);
        let mut src = vec![0u8; rows * cols];
        for x in 0..cols {
            src[2 * cols + x] = 255;
        }
        for y in 6..10 {
            for x in 6..10 {
                src[y * cols + x] = 255;
            }
        }
        let (mut scratch, mut out) = (Vec::new(), Vec::new());
        open3x3(&src, cols, &mut scratch, &mut out);
        assert!(out[2 * cols..3 * cols].iter().all(|&p| p == 0));
        assert_eq!(out.iter().filter(|&&p| p != 0).count(), 16);
    }

    #[test]
    fn and_and_not_count_and_copy_are_opencvs() {
        for seed in 0..60u64 {
            let (rows, cols) = (1 + (seed % 17) as i32, 1 + (seed * 5 % 29) as i32);
            let (a, b) = (
                mask(rows, cols, seed, seed % 2 == 0),
                mask(rows, cols, seed + 1000, false),
            );
            let mut want = Mat::default();
            let mut got = Mat::default();
            core::bitwise_and(&a, &b, &mut want, &core::no_array()).unwrap();
            and(&a, &b, &mut got).unwrap();
            assert_eq!(got.data_bytes().unwrap(), want.data_bytes().unwrap());
            let mut not_b = Mat::default();
            core::bitwise_not(&b, &mut not_b, &core::no_array()).unwrap();
            core::bitwise_and(&a, &not_b, &mut want, &core::no_array()).unwrap();
            and_not(&a, &b, &mut got).unwrap();
            assert_eq!(got.data_bytes().unwrap(), want.data_bytes().unwrap());
            assert_eq!(
                count_set(&a).unwrap() as i32,
                core::count_non_zero(&a).unwrap()
            );
            copy(&a, &mut got).unwrap();
            assert_eq!(got.data_bytes().unwrap(), a.data_bytes().unwrap());
        }
    }

    #[test]
    fn masks_of_other_sizes_or_types_are_refused_by_name() {
        let a = mask(4, 5, 1, false);
        let b = mask(5, 4, 2, false);
        let err = and(&a, &b, &mut Mat::default()).unwrap_err();
        assert!(err.message.contains("sizes"), "{}", err.message);
        let colour =
            Mat::new_rows_cols_with_default(4, 5, core::CV_8UC3, Scalar::all(0.0)).unwrap();
        let err = count_set(&colour).unwrap_err();
        assert!(err.message.contains("one byte"), "{}", err.message);
        let err =
            resize_nearest(&a, Size::new(0, 3), &mut Vec::new(), &mut Mat::default()).unwrap_err();
        assert!(err.message.contains("resize"), "{}", err.message);
    }

    #[test]
    fn the_nearest_pixel_resize_is_opencvs() {
        let mut columns = Vec::new();
        let mut got = Mat::default();
        // The working size to the flow's at 1080p and 720p, and odd ratios both ways.
        let sizes = [
            (Size::new(480, 270), Size::new(640, 360)),
            (Size::new(480, 270), Size::new(960, 540)),
            (Size::new(427, 240), Size::new(640, 360)),
            (Size::new(640, 360), Size::new(480, 270)),
            (Size::new(7, 5), Size::new(13, 11)),
            (Size::new(13, 11), Size::new(7, 5)),
            (Size::new(1, 1), Size::new(3, 2)),
            (Size::new(333, 187), Size::new(640, 359)),
        ];
        for (seed, (from, to)) in sizes.into_iter().enumerate() {
            let src = mask(from.height, from.width, seed as u64, true);
            let mut want = Mat::default();
            imgproc::resize(&src, &mut want, to, 0.0, 0.0, imgproc::INTER_NEAREST).unwrap();
            resize_nearest(&src, to, &mut columns, &mut got).unwrap();
            assert_eq!(
                got.data_bytes().unwrap(),
                want.data_bytes().unwrap(),
                "{from:?} -> {to:?}"
            );
        }
    }
}
