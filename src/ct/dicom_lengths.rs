//! A walk over a DICOM file's element headers that checks every declared value length against
//! the bytes that are left, before `dicom-object` parses it. The parser reserves and zero-fills
//! a value's declared length before reading it, so a 6 kB file whose one length field says
//! 4 GiB costs 4 GiB (found by the fuzzing harness, `FUZZING.md`). Written by hand: it reads
//! only tags, VRs and lengths — explicit and implicit VR, little and big endian, sequences and
//! items of defined or undefined length, encapsulated pixel data.

use dicom_core::dictionary::{DataDictionary, VirtualVr};
use dicom_core::{Tag, VR};
use dicom_dictionary_std::StandardDataDictionary;

const UNDEFINED: u32 = 0xFFFF_FFFF;
/// Nesting deeper than any real data set (sequences in items in sequences…).
const MAX_DEPTH: usize = 64;

#[derive(Clone, Copy, PartialEq)]
enum Syntax {
    ExplicitLe,
    ImplicitLe,
    ExplicitBe,
}

/// Checks the element lengths of a whole DICOM file (with or without its 128-byte preamble).
/// The error says which element and where.
pub fn check(b: &[u8]) -> Result<(), String> {
    let start = if b.len() >= 132 && &b[128..132] == b"DICM" {
        132
    } else {
        0
    };
    // the file meta group is explicit VR little endian; it names the data set's syntax
    let (meta_end, syntax) = meta(b, start)?;
    Walker {
        b,
        syntax,
        depth: 0,
    }
    .elements(meta_end, b.len(), false)
}

/// The end of the file meta group (0002,xxxx) and the transfer syntax it names.
fn meta(b: &[u8], start: usize) -> Result<(usize, Syntax), String> {
    let w = Walker {
        b,
        syntax: Syntax::ExplicitLe,
        depth: 0,
    };
    let mut p = start;
    let mut syntax = Syntax::ExplicitLe;
    while p + 8 <= b.len() && w.u16(p) == 0x0002 {
        let (tag, vr, len, hdr) = w.header(p)?;
        let end = w.value_end(p, hdr, len, tag, b.len())?;
        if tag == Tag(0x0002, 0x0010) && vr == Some(VR::UI) {
            let uid = String::from_utf8_lossy(&b[p + hdr..end]);
            syntax = match uid.trim_end_matches(['\0', ' ']) {
                "1.2.840.10008.1.2" => Syntax::ImplicitLe,
                "1.2.840.10008.1.2.2" => Syntax::ExplicitBe,
                "1.2.840.10008.1.2.1.99" => {
                    return Err("the deflated transfer syntax is not read".into())
                }
                _ => Syntax::ExplicitLe,
            };
        }
        p = end;
    }
    Ok((p, syntax))
}

struct Walker<'a> {
    b: &'a [u8],
    syntax: Syntax,
    depth: usize,
}

impl Walker<'_> {
    fn u16(&self, p: usize) -> u16 {
        let a = [self.b[p], self.b[p + 1]];
        match self.syntax {
            Syntax::ExplicitBe => u16::from_be_bytes(a),
            _ => u16::from_le_bytes(a),
        }
    }

    fn u32(&self, p: usize) -> u32 {
        let a = [self.b[p], self.b[p + 1], self.b[p + 2], self.b[p + 3]];
        match self.syntax {
            Syntax::ExplicitBe => u32::from_be_bytes(a),
            _ => u32::from_le_bytes(a),
        }
    }

    /// Tag, VR (explicit syntaxes), value length and header size of the element at `p`.
    fn header(&self, p: usize) -> Result<(Tag, Option<VR>, u32, usize), String> {
        if p + 8 > self.b.len() {
            return Err(format!("at byte {p}: an element header is cut short"));
        }
        let tag = Tag(self.u16(p), self.u16(p + 2));
        // items and delimiters carry no VR in any syntax
        if tag.group() == 0xFFFE || self.syntax == Syntax::ImplicitLe {
            return Ok((tag, None, self.u32(p + 4), 8));
        }
        let Some(vr) = VR::from_binary([self.b[p + 4], self.b[p + 5]]) else {
            // a parser would guess at the length field's width: refuse instead
            return Err(format!(
                "at byte {p}: element ({:04X},{:04X}) has no valid VR",
                tag.group(),
                tag.element()
            ));
        };
        let vr = Some(vr);
        let long = matches!(
            vr,
            Some(
                VR::OB
                    | VR::OD
                    | VR::OF
                    | VR::OL
                    | VR::OV
                    | VR::OW
                    | VR::SQ
                    | VR::SV
                    | VR::UC
                    | VR::UN
                    | VR::UR
                    | VR::UT
                    | VR::UV
            )
        );
        if long {
            if p + 12 > self.b.len() {
                return Err(format!("at byte {p}: an element header is cut short"));
            }
            Ok((tag, vr, self.u32(p + 8), 12))
        } else {
            Ok((tag, vr, self.u16(p + 6) as u32, 8))
        }
    }

    /// Where a defined-length value ends; an error when it runs past `to` (the end of what holds
    /// it: the file, a sequence or an item).
    fn value_end(
        &self,
        p: usize,
        hdr: usize,
        len: u32,
        tag: Tag,
        to: usize,
    ) -> Result<usize, String> {
        let from = p + hdr;
        let left = to.saturating_sub(from);
        if len as usize > left {
            return Err(format!(
                "at byte {p}: element ({:04X},{:04X}) declares {len} bytes of value, {left} remain",
                tag.group(),
                tag.element()
            ));
        }
        Ok(from + len as usize)
    }

    fn is_sequence(&self, tag: Tag, vr: Option<VR>) -> bool {
        match vr {
            Some(v) => v == VR::SQ,
            // implicit VR: the dictionary knows
            None => StandardDataDictionary
                .by_tag(tag)
                .is_some_and(|e| matches!(e.vr, VirtualVr::Exact(VR::SQ))),
        }
    }

    /// Walks the elements in `from..to`; `fragments`: items hold raw bytes (encapsulated pixel
    /// data), not elements.
    fn elements(&mut self, from: usize, to: usize, fragments: bool) -> Result<(), String> {
        if self.depth > MAX_DEPTH {
            return Err(format!(
                "at byte {from}: sequences nested deeper than {MAX_DEPTH}"
            ));
        }
        let mut p = from;
        let mut fragments = fragments;
        while p < to {
            let (tag, vr, len, hdr) = self.header(p)?;
            if tag.group() == 0xFFFE {
                p += hdr;
                match tag.element() {
                    // an item: its content is checked where it is (defined) or follows (undefined)
                    0xE000 if len != UNDEFINED => {
                        let end = self.value_end(p - hdr, hdr, len, tag, to)?;
                        if !fragments {
                            self.depth += 1;
                            self.elements(p, end, false)?;
                            self.depth -= 1;
                        }
                        p = end;
                    }
                    // the end of a sequence (or of the pixel fragments)
                    0xE0DD => fragments = false,
                    _ => {}
                }
                continue;
            }
            if len == UNDEFINED {
                // a sequence, or encapsulated pixel data, whose items follow
                p += hdr;
                if tag == Tag(0x7FE0, 0x0010) {
                    fragments = true;
                }
                continue;
            }
            let end = self.value_end(p, hdr, len, tag, to)?;
            if self.is_sequence(tag, vr) {
                self.depth += 1;
                self.elements(p + hdr, end, false)?;
                self.depth -= 1;
            }
            p = end;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Explicit VR LE elements after a preamble and a one-element meta group.
    fn file(body: &[u8]) -> Vec<u8> {
        let mut f = vec![0u8; 128];
        f.extend(b"DICM");
        let ts = b"1.2.840.10008.1.2.1\0";
        f.extend([0x02, 0x00, 0x10, 0x00, b'U', b'I']);
        f.extend((ts.len() as u16).to_le_bytes());
        f.extend(ts);
        f.extend(body);
        f
    }

    fn element(group: u16, elem: u16, vr: &[u8; 2], value: &[u8]) -> Vec<u8> {
        let mut e = group.to_le_bytes().to_vec();
        e.extend(elem.to_le_bytes());
        e.extend(vr);
        if matches!(vr, b"OB" | b"OW" | b"SQ" | b"UN" | b"UT") {
            e.extend([0, 0]);
            e.extend((value.len() as u32).to_le_bytes());
        } else {
            e.extend((value.len() as u16).to_le_bytes());
        }
        e.extend(value);
        e
    }

    #[test]
    fn honest_lengths_pass_and_a_lying_one_is_named() {
        let mut body = element(0x0010, 0x0010, b"PN", b"Doe^Jane");
        body.extend(element(0x7FE0, 0x0010, b"OW", &[1, 0, 2, 0]));
        assert_eq!(check(&file(&body)), Ok(()));
        // the pixel data says 4 GiB
        let mut lying = file(&body);
        let n = lying.len();
        lying[n - 8..n - 4].copy_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
        let e = check(&lying).unwrap_err();
        assert!(e.contains("(7FE0,0010) declares 4294967280 bytes"), "{e}");
    }

    #[test]
    fn sequences_are_walked_inside() {
        // a defined-length sequence whose one item holds an element that lies
        let inner = element(0x0008, 0x0100, b"SH", b"T-D1100 ");
        let mut item = vec![0xFE, 0xFF, 0x00, 0xE0];
        item.extend((inner.len() as u32).to_le_bytes());
        item.extend(&inner);
        let body = element(0x0008, 0x2218, b"SQ", &item);
        assert_eq!(check(&file(&body)), Ok(()));
        let mut lying = file(&body);
        let n = lying.len();
        // the inner SH length (2 bytes before its value of 8)
        lying[n - 10..n - 8].copy_from_slice(&500u16.to_le_bytes());
        assert!(check(&lying).unwrap_err().contains("(0008,0100)"));
    }
}
