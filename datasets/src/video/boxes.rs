//! A check of an mp4 file's box tree before re_mp4 parses it. re_mp4 trusts each child box's
//! declared size: one smaller than its own header makes it seek back to that box and read it
//! again, forever (found by `fuzz_video`). So every box it descends into must cover its header
//! and end inside its parent.

/// Containers re_mp4 walks, with the bytes of fields before their child boxes.
fn children_offset(kind: &[u8; 4]) -> Option<usize> {
    match kind {
        b"moov" | b"trak" | b"mdia" | b"minf" | b"stbl" | b"dinf" | b"edts" | b"udta" | b"mvex"
        | b"moof" | b"traf" => Some(0),
        // Version, flags and the entry count, then the sample entries.
        b"stsd" => Some(8),
        // A visual sample entry's 78 bytes of fields, then its configuration boxes.
        b"avc1" | b"avc3" | b"av01" | b"hev1" | b"hvc1" | b"vp08" | b"vp09" => Some(78),
        _ => None,
    }
}

/// The deepest nesting accepted (a real file nests about 8 deep).
const MAX_DEPTH: usize = 16;

/// Checks the boxes of `bytes`; the error names the first bad box and its offset.
pub fn check(bytes: &[u8]) -> Result<(), String> {
    walk(bytes, 0, bytes.len(), 0)
}

fn walk(bytes: &[u8], start: usize, end: usize, depth: usize) -> Result<(), String> {
    if depth > MAX_DEPTH {
        return Err(format!(
            "boxes nested deeper than {MAX_DEPTH} at byte {start}"
        ));
    }
    let mut at = start;
    while at < end {
        let left = end - at;
        if left < 8 {
            return Err(format!(
                "{left} stray bytes at byte {at}, too few for a box header"
            ));
        }
        let word = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().expect("4 bytes"));
        let kind: [u8; 4] = bytes[at + 4..at + 8].try_into().expect("4 bytes");
        let name = String::from_utf8_lossy(&kind).into_owned();
        let (header, size) = match word(at) {
            0 => {
                return Err(format!(
                    "box '{name}' at byte {at}: size 0 (to the end of the file) is not supported"
                ));
            }
            1 if left >= 16 => (
                16,
                (u64::from(word(at + 8)) << 32) | u64::from(word(at + 12)),
            ),
            1 => {
                return Err(format!(
                    "box '{name}' at byte {at}: its 64-bit size is cut off"
                ));
            }
            n => (8, u64::from(n)),
        };
        if size < header as u64 || size > left as u64 {
            return Err(format!(
                "box '{name}' at byte {at}: size {size} does not fit between its {header}-byte header and the {left} bytes left"
            ));
        }
        let box_end = at + size as usize;
        if let Some(offset) = children_offset(&kind) {
            let first = at + header + offset;
            if first > box_end {
                return Err(format!(
                    "box '{name}' at byte {at}: {size} bytes, too short for its fields"
                ));
            }
            walk(bytes, first, box_end, depth + 1)?;
        }
        at = box_end;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed(kind: &[u8; 4], body: &[u8]) -> Vec<u8> {
        let mut b = ((body.len() + 8) as u32).to_be_bytes().to_vec();
        b.extend_from_slice(kind);
        b.extend_from_slice(body);
        b
    }

    #[test]
    fn nested_boxes_that_tile_their_parents_pass() {
        let minf = boxed(
            b"minf",
            &[boxed(b"vmhd", &[0; 12]), boxed(b"dinf", &[])].concat(),
        );
        let file = [
            boxed(b"ftyp", b"isom"),
            boxed(b"moov", &boxed(b"trak", &minf)),
        ]
        .concat();
        check(&file).unwrap();
    }

    #[test]
    fn a_child_smaller_than_its_header_is_refused() {
        // The box re_mp4 would read forever: a 4-byte 'vmhd' inside 'minf'.
        let mut vmhd = boxed(b"vmhd", &[0; 12]);
        vmhd[..4].copy_from_slice(&4u32.to_be_bytes());
        let file = boxed(b"moov", &boxed(b"minf", &vmhd));
        let e = check(&file).unwrap_err();
        assert!(e.contains("'vmhd'") && e.contains("size 4"), "{e}");
    }

    #[test]
    fn sizes_past_the_parent_and_stray_bytes_are_refused() {
        let mut moov = boxed(b"moov", &boxed(b"trak", &[0; 8]));
        moov[11] = 200;
        assert!(check(&moov).unwrap_err().contains("'trak'"));
        let stray = [boxed(b"ftyp", b"isom"), vec![0, 0, 0]].concat();
        assert!(check(&stray).unwrap_err().contains("stray"));
    }
}
