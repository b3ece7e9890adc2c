//! The extra-bytes layout of a delivered strip's rewrite: the input's own fields kept in place,
//! those named like the fields rigor adds dropped (they are replaced), rigor's float32 fields
//! appended (LAS 1.4 R15, Table 24).

use las::Vlr;

use crate::io::las::extra_field_size;

/// Extra Bytes descriptor length.
const DESCRIPTOR_LEN: usize = 192;

/// How the input's extra bytes become the output's.
#[derive(Debug, Clone, PartialEq)]
pub struct ExtraLayout {
    /// Byte ranges of the input's extra bytes that are kept, in order.
    keep: Vec<(usize, usize)>,
    /// Bytes per point in the output.
    pub len: usize,
    /// The output's Extra Bytes VLR.
    pub vlr: Vlr,
    /// Names of the input fields that were replaced.
    pub replaced: Vec<String>,
}

fn name_of(d: &[u8]) -> String {
    let raw = &d[4..36];
    let end = raw.iter().position(|&b| b == 0).unwrap_or(raw.len());
    String::from_utf8_lossy(&raw[..end]).into_owned()
}

impl ExtraLayout {
    /// `input`: the input's Extra Bytes VLR data (if any) and its extra bytes per point;
    /// `added`: rigor's float32 fields (name, description). Bytes the descriptors do not cover
    /// are kept as an untyped field.
    pub fn new(
        input: Option<&[u8]>,
        input_len: usize,
        added: &[(&str, &str)],
    ) -> std::result::Result<ExtraLayout, String> {
        let mut descriptors: Vec<[u8; DESCRIPTOR_LEN]> = Vec::new();
        let mut keep = Vec::new();
        let mut replaced = Vec::new();
        let mut offset = 0usize;
        for d in input.unwrap_or(&[]).chunks_exact(DESCRIPTOR_LEN) {
            let size = extra_field_size(d[2], d[3]).ok_or_else(|| {
                format!(
                    "extra bytes field \"{}\" has data type {}, which LAS 1.4 does not define",
                    name_of(d),
                    d[2]
                )
            })?;
            if offset + size > input_len {
                return Err(format!(
                    "the Extra Bytes descriptors need {} bytes per point but the records carry {input_len}",
                    offset + size
                ));
            }
            let name = name_of(d);
            if added.iter().any(|(n, _)| *n == name) {
                replaced.push(name);
            } else {
                descriptors.push(d.try_into().expect("192 bytes"));
                keep.push((offset, offset + size));
            }
            offset += size;
        }
        if offset < input_len {
            // Undescribed bytes: kept, as one untyped field.
            let mut d = [0u8; DESCRIPTOR_LEN];
            let n = input_len - offset;
            if n > 255 {
                return Err(format!(
                    "{n} extra bytes per point are not described by an Extra Bytes VLR"
                ));
            }
            d[3] = n as u8;
            let name = b"undescribed";
            d[4..4 + name.len()].copy_from_slice(name);
            descriptors.push(d);
            keep.push((offset, input_len));
        }
        let kept: usize = keep.iter().map(|(a, b)| b - a).sum();
        for (name, description) in added {
            let mut d = [0u8; DESCRIPTOR_LEN];
            d[2] = 9; // float32
            d[4..4 + name.len()].copy_from_slice(name.as_bytes());
            d[160..160 + description.len()].copy_from_slice(description.as_bytes());
            descriptors.push(d);
        }
        Ok(ExtraLayout {
            keep,
            len: kept + 4 * added.len(),
            vlr: Vlr {
                user_id: "LASF_Spec".into(),
                record_id: 4,
                description: "Extra Bytes Record".into(),
                data: descriptors.concat(),
            },
            replaced,
        })
    }

    /// The output point's extra bytes: the kept input bytes, then `values` as float32.
    pub fn rewrite(&self, input: &[u8], values: &[f32], out: &mut Vec<u8>) {
        out.clear();
        for &(a, b) in &self.keep {
            out.extend_from_slice(&input[a..b]);
        }
        for v in values {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn descriptor(name: &str, data_type: u8) -> [u8; DESCRIPTOR_LEN] {
        let mut d = [0u8; DESCRIPTOR_LEN];
        d[2] = data_type;
        d[4..4 + name.len()].copy_from_slice(name.as_bytes());
        d
    }

    #[test]
    fn keeps_foreign_fields_and_replaces_same_named_ones() {
        // An f64 "height_above_ground", a u16 "sigma_z" (replaced), a u8 "flags".
        let vlr = [
            descriptor("height_above_ground", 10),
            descriptor("sigma_z", 3),
            descriptor("flags", 1),
        ]
        .concat();
        let l = ExtraLayout::new(Some(&vlr), 11, &[("sigma_x", "a"), ("sigma_z", "b")]).unwrap();
        assert_eq!(l.replaced, vec!["sigma_z".to_string()]);
        assert_eq!(l.len, 8 + 1 + 8);
        let input: Vec<u8> = (0u8..11).collect();
        let mut out = Vec::new();
        l.rewrite(&input, &[1.5, -2.0], &mut out);
        assert_eq!(&out[..8], &input[..8]);
        assert_eq!(out[8], 10);
        assert_eq!(f32::from_le_bytes(out[9..13].try_into().unwrap()), 1.5);
        assert_eq!(f32::from_le_bytes(out[13..17].try_into().unwrap()), -2.0);
        let names: Vec<String> = l
            .vlr
            .data
            .chunks_exact(DESCRIPTOR_LEN)
            .map(name_of)
            .collect();
        assert_eq!(
            names,
            ["height_above_ground", "flags", "sigma_x", "sigma_z"]
        );
    }

    #[test]
    fn undescribed_bytes_are_kept_and_bad_descriptors_refused() {
        let l = ExtraLayout::new(None, 3, &[("total_thu", "")]).unwrap();
        assert_eq!(l.len, 7);
        let mut out = Vec::new();
        l.rewrite(&[7, 8, 9], &[0.25], &mut out);
        assert_eq!(&out[..3], &[7, 8, 9]);
        let too_long = descriptor("big", 10);
        assert!(ExtraLayout::new(Some(&too_long), 4, &[]).is_err());
        let unknown = descriptor("x", 31);
        assert!(ExtraLayout::new(Some(&unknown), 8, &[]).is_err());
    }
}
