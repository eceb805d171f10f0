//! SSE4.1 byte shuffles shared by the NV12 and UYVY pickers and the HSV conversion: sixteen
//! bytes picked out of registers at fixed places, three-channel pixels' channels taken apart
//! (48 bytes into three registers of sixteen) and put back together. Each is `#[inline]`:
//! called rather than inlined, `interleaved` alone took a tenth of the NV12 picker's time
//! (a profile of it, 2026-12-24).

use std::arch::x86_64::*;

/// The shuffles that interleave three registers of sixteen (channels 0, 1, 2) into 48 bytes:
/// `[output register][source channel][byte]`.
const fn interleave() -> [[[i8; 16]; 3]; 3] {
    let mut out = [[[-1i8; 16]; 3]; 3];
    let mut i = 0;
    while i < 48 {
        let (pixel, channel) = (i / 3, i % 3);
        out[i / 16][channel][i % 16] = pixel as i8;
        i += 1;
    }
    out
}
pub const INTERLEAVE: [[[i8; 16]; 3]; 3] = interleave();

/// The shuffles that take one channel of sixteen three-channel pixels out of their 48 bytes
/// (three registers): `[channel][source register][byte]`.
const fn deinterleave() -> [[[i8; 16]; 3]; 3] {
    let mut out = [[[-1i8; 16]; 3]; 3];
    let mut i = 0;
    while i < 48 {
        let (pixel, channel) = (i / 3, i % 3);
        out[channel][i / 16][pixel] = (i % 16) as i8;
        i += 1;
    }
    out
}
pub const DEINTERLEAVE: [[[i8; 16]; 3]; 3] = deinterleave();

/// The 16 bytes at the start of `bytes`.
#[inline]
#[target_feature(enable = "sse4.1")]
pub fn load(bytes: &[u8]) -> __m128i {
    let bytes = &bytes[..16];
    // SAFETY: reads the 16 bytes of `bytes`, unaligned loads allowed.
    unsafe { _mm_loadu_si128(bytes.as_ptr().cast()) }
}

/// `word` into the 16 bytes at the start of `out`.
#[inline]
#[target_feature(enable = "sse4.1")]
pub fn store(word: __m128i, out: &mut [u8]) {
    let out = &mut out[..16];
    // SAFETY: writes the 16 bytes of `out`, unaligned stores allowed.
    unsafe { _mm_storeu_si128(out.as_mut_ptr().cast(), word) };
}

#[inline]
#[target_feature(enable = "sse4.1")]
fn table(t: &[i8; 16]) -> __m128i {
    // SAFETY: an unaligned load of 16 bytes from a 16-byte array.
    unsafe { _mm_loadu_si128(t.as_ptr().cast()) }
}

/// Sixteen bytes picked out of `N` registers by `N` shuffles.
#[inline]
#[target_feature(enable = "sse4.1")]
pub fn pick<const N: usize>(regs: [__m128i; N], shuffles: &[[i8; 16]; N]) -> __m128i {
    let mut out = _mm_setzero_si128();
    for (r, t) in regs.iter().zip(shuffles) {
        out = _mm_or_si128(out, _mm_shuffle_epi8(*r, table(t)));
    }
    out
}

/// The three channels of the sixteen pixels in the first 48 bytes of `bytes`.
#[inline]
#[target_feature(enable = "sse4.1")]
pub fn channels(bytes: &[u8]) -> [__m128i; 3] {
    let regs = [load(bytes), load(&bytes[16..]), load(&bytes[32..])];
    [
        pick(regs, &DEINTERLEAVE[0]),
        pick(regs, &DEINTERLEAVE[1]),
        pick(regs, &DEINTERLEAVE[2]),
    ]
}

/// Three channels of sixteen pixels interleaved into the first 48 bytes of `out`.
#[inline]
#[target_feature(enable = "sse4.1")]
pub fn interleaved(channels: [__m128i; 3], out: &mut [u8]) {
    for (k, dst) in out[..48].chunks_exact_mut(16).enumerate() {
        store(pick(channels, &INTERLEAVE[k]), dst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channels_apart_and_back_are_the_bytes() {
        if !std::arch::is_x86_feature_detected!("sse4.1") {
            return;
        }
        let bytes: Vec<u8> = (0..48u8)
            .map(|i| i.wrapping_mul(37).wrapping_add(5))
            .collect();
        // SAFETY: the processor has SSE4.1, checked above.
        let [a, b, c] = unsafe { channels(&bytes) };
        let mut out = [0u8; 16];
        for (channel, reg) in [a, b, c].into_iter().enumerate() {
            // SAFETY: as above.
            unsafe { store(reg, &mut out) };
            let want: Vec<u8> = (0..16).map(|p| bytes[3 * p + channel]).collect();
            assert_eq!(out.to_vec(), want, "channel {channel}");
        }
        let mut back = [0u8; 48];
        // SAFETY: as above.
        unsafe { interleaved([a, b, c], &mut back) };
        assert_eq!(back.to_vec(), bytes);
    }
}
