//! A guard in front of the mcap crate's record parser. That parser reads a string's or a map's
//! u32 length and reserves that much memory before it checks that the record holds it, so a
//! damaged length in a 100-byte record asks for 4 GiB (found by `fuzz_mcap`). The log reader
//! parses only the records it uses, and each only after [`check`] has walked its length fields
//! and found every one inside the record.

use mcap::records::op;

/// The fields of a record, up to where the parser's own bounds checks take over.
#[derive(Clone, Copy)]
enum Field {
    U16,
    /// A u32 byte length and that many bytes.
    Str,
    /// A u32 byte length and that many bytes of string pairs.
    Map,
}

/// Whether the reader parses records of `opcode` at all: the ones a log's messages, schemas,
/// metadata and end are read from. The rest (indexes, statistics, attachments, unknown
/// records) are skipped unparsed.
pub(super) fn is_read(opcode: u8) -> bool {
    layout(opcode).is_some()
}

fn layout(opcode: u8) -> Option<&'static [Field]> {
    use Field::*;
    Some(match opcode {
        op::HEADER => &[Str, Str],
        op::SCHEMA => &[U16, Str, Str],
        op::CHANNEL => &[U16, U16, Str, Str, Map],
        op::METADATA => &[Str, Map],
        // Fixed-size fields only; the parser checks a message's data against the record.
        op::MESSAGE | op::DATA_END | op::FOOTER => &[],
        _ => return None,
    })
}

/// Checks that every length field of `body`, a record of `opcode`, lies inside it.
pub(super) fn check(opcode: u8, body: &[u8]) -> Result<(), String> {
    let Some(fields) = layout(opcode) else {
        return Ok(());
    };
    let mut at = 0;
    for field in fields {
        at = match field {
            Field::U16 => fixed(body, at, 2),
            Field::Str => sized(body, at),
            Field::Map => map(body, at),
        }
        .ok_or_else(|| format!("record 0x{opcode:02x}: a length field runs past the record"))?;
    }
    Ok(())
}

fn fixed(body: &[u8], at: usize, n: usize) -> Option<usize> {
    let end = at.checked_add(n)?;
    (end <= body.len()).then_some(end)
}

/// The end of a u32-length-prefixed field starting at `at`.
fn sized(body: &[u8], at: usize) -> Option<usize> {
    let start = fixed(body, at, 4)?;
    let len = u32::from_le_bytes(body[at..start].try_into().ok()?) as usize;
    fixed(body, start, len)
}

fn map(body: &[u8], at: usize) -> Option<usize> {
    let end = sized(body, at)?;
    let inside = &body[..end];
    let mut p = at + 4;
    while p < end {
        p = sized(inside, sized(inside, p)?)?;
    }
    Some(end)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn string(s: &str) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s.as_bytes());
        v
    }

    #[test]
    fn a_length_past_the_record_is_caught_before_parsing() {
        let mut metadata = string("episode");
        let mut pairs = string("task");
        pairs.extend(string("open"));
        metadata.extend((pairs.len() as u32).to_le_bytes());
        metadata.extend(&pairs);
        check(op::METADATA, &metadata).unwrap();
        assert!(mcap::parse_record(op::METADATA, &metadata).is_ok());
        let mut huge = metadata.clone();
        huge[0..4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(check(op::METADATA, &huge).is_err());
        let mut inner = metadata.clone();
        let key_len = 4 + 7 + 4;
        inner[key_len..key_len + 4].copy_from_slice(&1000u32.to_le_bytes());
        assert!(check(op::METADATA, &inner).is_err());
        assert!(check(op::METADATA, &metadata[..metadata.len() - 1]).is_err());
        assert!(!is_read(op::STATISTICS) && is_read(op::MESSAGE));
    }
}
