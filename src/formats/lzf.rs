//! LZF (Marc Lehmann's liblzf format), as PCD's `binary_compressed` uses it.
//!
//! A stream is a sequence of chunks; control byte c: c < 32 → a literal run of c + 1 bytes
//! follows; otherwise a back reference of length (c >> 5) + 2 (7 → one more length byte
//! added) at distance ((c & 31) << 8 | next byte) + 1 behind the output position.

/// Why a stream does not decompress to the expected size.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LzfError {
    /// Offset in the compressed stream where decoding stopped.
    pub offset: usize,
    pub message: String,
}

/// Decompresses `input`, which must produce exactly `expected` bytes.
///
/// The output never grows past `expected` (the caller bounds `expected` by the input's
/// size: LZF expands at most 88× — a 3-byte back reference makes 264 bytes).
pub fn decompress(input: &[u8], expected: usize) -> Result<Vec<u8>, LzfError> {
    let mut out: Vec<u8> = Vec::with_capacity(expected);
    let mut i = 0usize;
    let err = |offset: usize, m: String| Err(LzfError { offset, message: m });
    while i < input.len() {
        let at = i;
        let c = input[i] as usize;
        i += 1;
        if c < 32 {
            let n = c + 1;
            if i + n > input.len() {
                return err(at, format!("literal run of {n} bytes runs past the end of the stream"));
            }
            if out.len() + n > expected {
                return err(at, format!("output exceeds the declared {expected} bytes"));
            }
            out.extend_from_slice(&input[i..i + n]);
            i += n;
        } else {
            let mut len = c >> 5;
            if len == 7 {
                let Some(&b) = input.get(i) else {
                    return err(at, "back reference cut off at the end of the stream".into());
                };
                len += b as usize;
                i += 1;
            }
            len += 2;
            let Some(&lo) = input.get(i) else {
                return err(at, "back reference cut off at the end of the stream".into());
            };
            i += 1;
            let dist = ((c & 31) << 8 | lo as usize) + 1;
            if dist > out.len() {
                return err(at, format!("back reference {dist} bytes behind, only {} decoded", out.len()));
            }
            if out.len() + len > expected {
                return err(at, format!("output exceeds the declared {expected} bytes"));
            }
            let start = out.len() - dist;
            // Byte by byte: a reference may overlap the bytes it produces (run-length).
            for k in 0..len {
                let b = out[start + k];
                out.push(b);
            }
        }
    }
    if out.len() != expected {
        return err(input.len(), format!("stream decodes to {} bytes, the header declares {expected}", out.len()));
    }
    Ok(out)
}

/// Compresses `input` to a valid LZF stream (greedy matching with a hash of 3-byte
/// prefixes; used to write `binary_compressed` PCD files).
pub fn compress(input: &[u8]) -> Vec<u8> {
    const HASH_BITS: u32 = 14;
    const MAX_OFF: usize = 1 << 13;
    const MAX_REF: usize = (1 << 8) + (1 << 3); // 264
    let mut table = vec![usize::MAX; 1 << HASH_BITS];
    let mut out = Vec::with_capacity(input.len() + input.len() / 32 + 2);
    let mut lit: Vec<u8> = Vec::with_capacity(32);
    let flush = |lit: &mut Vec<u8>, out: &mut Vec<u8>| {
        if !lit.is_empty() {
            out.push((lit.len() - 1) as u8);
            out.extend_from_slice(lit);
            lit.clear();
        }
    };
    let mut i = 0usize;
    while i < input.len() {
        if i + 2 < input.len() {
            let h = ((input[i] as u32) << 16 | (input[i + 1] as u32) << 8 | input[i + 2] as u32)
                .wrapping_mul(2_654_435_761)
                >> (32 - HASH_BITS);
            let cand = table[h as usize];
            table[h as usize] = i;
            if cand != usize::MAX && i - cand <= MAX_OFF && input[cand..cand + 3] == input[i..i + 3] {
                let max = (input.len() - i).min(MAX_REF);
                let mut len = 3;
                while len < max && input[cand + len] == input[i + len] {
                    len += 1;
                }
                flush(&mut lit, &mut out);
                let off = i - cand - 1;
                let l = len - 2;
                if l < 7 {
                    out.push(((l << 5) | (off >> 8)) as u8);
                } else {
                    out.push(((7 << 5) | (off >> 8)) as u8);
                    out.push((l - 7) as u8);
                }
                out.push((off & 0xff) as u8);
                i += len;
                continue;
            }
        }
        lit.push(input[i]);
        if lit.len() == 32 {
            flush(&mut lit, &mut out);
        }
        i += 1;
    }
    flush(&mut lit, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_made_stream_with_an_overlapping_reference() {
        // "ab" literal, then a reference of length 5 at distance 2: "ababa" → "abababa".
        // len 5 → (5 − 2) = 3 in the top bits; distance 2 → offset field 1.
        let stream = [1u8, b'a', b'b', (3 << 5) as u8, 1];
        assert_eq!(decompress(&stream, 7).unwrap(), b"abababa");
        // The same stream with a wrong declared size is refused, in both directions.
        assert!(decompress(&stream, 6).is_err());
        assert!(decompress(&stream, 8).is_err());
    }

    #[test]
    fn long_reference_uses_the_extra_length_byte() {
        // 1 literal 'z', then a reference of length 2 + 7 + 100 = 109 at distance 1.
        let stream = [0u8, b'z', 7 << 5, 100, 0];
        assert_eq!(decompress(&stream, 110).unwrap(), vec![b'z'; 110]);
    }

    #[test]
    fn reference_before_the_start_is_an_error() {
        let e = decompress(&[0u8, b'x', 1 << 5, 5], 10).unwrap_err();
        assert_eq!(e.offset, 2);
        assert!(e.message.contains("behind"), "{}", e.message);
    }

    #[test]
    fn round_trip_of_repetitive_and_random_bytes() {
        let mut data: Vec<u8> = (0..5000u32).map(|i| (i % 7) as u8).collect();
        let mut x = 12345u32;
        data.extend((0..3000).map(|_| {
            x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
            (x >> 16) as u8
        }));
        let c = compress(&data);
        assert!(c.len() < data.len(), "repetitive half compresses");
        assert_eq!(decompress(&c, data.len()).unwrap(), data);
        assert_eq!(decompress(&compress(&[]), 0).unwrap(), Vec::<u8>::new());
    }
}
