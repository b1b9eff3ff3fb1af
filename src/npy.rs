//! Reader for NumPy .npy arrays and .npz archives (SMPL model files, REC-MV's smpl_rec.npz and camera.npz).
//! Little-endian numeric dtypes, C or Fortran order; arrays come back as f64 or i64 in C order.

use std::collections::HashMap;
use std::io::{Read, Seek};

#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    #[error("{key}: not a .npy array ({reason})")]
    Format { key: String, reason: String },
    #[error("{key}: dtype {dtype} is not supported (expected a little-endian number)")]
    Dtype { key: String, dtype: String },
    #[error("not a readable .npz archive: {0}")]
    Archive(String),
    #[error("missing key {0:?}")]
    Missing(String),
    #[error("{key}: expected shape {expected}, found {found:?}")]
    Shape {
        key: String,
        expected: String,
        found: Vec<usize>,
    },
    #[error("{key}: element {index} is not finite")]
    NonFinite { key: String, index: usize },
    #[error("reading {0}: {1}")]
    Io(String, std::io::Error),
}

/// One array, its shape and its values in C (row-major) order.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    pub shape: Vec<usize>,
    pub data: ArrayData,
}

#[derive(Debug, Clone, PartialEq)]
pub enum ArrayData {
    Float(Vec<f64>),
    Int(Vec<i64>),
    /// Byte strings (`S`/`U` dtypes, read as UTF-8 lossily, one string per element).
    Text(Vec<String>),
}

impl Array {
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Values as f64 (ints converted), or an error if text.
    pub fn to_f64(&self, key: &str) -> Result<Vec<f64>, NpyError> {
        match &self.data {
            ArrayData::Float(v) => Ok(v.clone()),
            ArrayData::Int(v) => Ok(v.iter().map(|&x| x as f64).collect()),
            ArrayData::Text(_) => Err(NpyError::Dtype {
                key: key.into(),
                dtype: "text".into(),
            }),
        }
    }

    /// Values as f32 after checking every one is finite.
    pub fn to_f32_finite(&self, key: &str) -> Result<Vec<f32>, NpyError> {
        let v = self.to_f64(key)?;
        if let Some(index) = v.iter().position(|x| !x.is_finite()) {
            return Err(NpyError::NonFinite {
                key: key.into(),
                index,
            });
        }
        Ok(v.into_iter().map(|x| x as f32).collect())
    }

    pub fn to_i64(&self, key: &str) -> Result<Vec<i64>, NpyError> {
        match &self.data {
            ArrayData::Int(v) => Ok(v.clone()),
            ArrayData::Float(v) if v.iter().all(|x| x.fract() == 0.0 && x.is_finite()) => {
                Ok(v.iter().map(|&x| x as i64).collect())
            }
            _ => Err(NpyError::Dtype {
                key: key.into(),
                dtype: "non-integer".into(),
            }),
        }
    }

    /// Checks the shape against a pattern where `None` matches any length.
    pub fn expect_shape(&self, key: &str, pattern: &[Option<usize>]) -> Result<(), NpyError> {
        let ok = self.shape.len() == pattern.len()
            && self
                .shape
                .iter()
                .zip(pattern)
                .all(|(s, p)| p.is_none_or(|p| p == *s));
        if ok {
            Ok(())
        } else {
            let expected = pattern
                .iter()
                .map(|p| p.map_or("N".to_string(), |n| n.to_string()))
                .collect::<Vec<_>>()
                .join(", ");
            Err(NpyError::Shape {
                key: key.into(),
                expected: format!("[{expected}]"),
                found: self.shape.clone(),
            })
        }
    }
}

/// Parses one .npy file's bytes. `key` names it in errors.
pub fn parse_npy(key: &str, bytes: &[u8]) -> Result<Array, NpyError> {
    let fmt = |reason: &str| NpyError::Format {
        key: key.into(),
        reason: reason.into(),
    };
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(fmt("missing magic"));
    }
    let major = bytes[6];
    let (header_len, start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(fmt("truncated header"));
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        }
        _ => return Err(fmt("unknown version")),
    };
    let header = bytes
        .get(start..start + header_len)
        .ok_or_else(|| fmt("truncated header"))?;
    let header = std::str::from_utf8(header).map_err(|_| fmt("header is not text"))?;
    let descr = dict_value(header, "descr").ok_or_else(|| fmt("no descr"))?;
    let quote = descr
        .chars()
        .next()
        .filter(|c| *c == '\'' || *c == '"')
        .ok_or_else(|| fmt("descr is not a string"))?;
    let descr = descr[1..].split(quote).next().unwrap_or("");
    let fortran = dict_value(header, "fortran_order").is_some_and(|v| v.starts_with("True"));
    let shape_text = dict_value(header, "shape").ok_or_else(|| fmt("no shape"))?;
    let shape: Vec<usize> = shape_text
        .trim_start_matches('(')
        .split(')')
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| fmt("bad shape")))
        .collect::<Result<_, _>>()?;
    let count: usize = shape
        .iter()
        .try_fold(1usize, |a, &b| a.checked_mul(b))
        .ok_or_else(|| fmt("shape overflows"))?;
    let body = &bytes[start + header_len..];
    let dtype_err = || NpyError::Dtype {
        key: key.into(),
        dtype: descr.to_string(),
    };
    let (endian, kind, size) = {
        let mut chars = descr.chars();
        let e = chars.next().ok_or_else(dtype_err)?;
        let k = chars.next().ok_or_else(dtype_err)?;
        let n: usize = chars.as_str().parse().map_err(|_| dtype_err())?;
        (e, k, n)
    };
    if endian == '>' && size > 1 {
        return Err(dtype_err());
    }
    let need = count.checked_mul(size).ok_or_else(|| fmt("shape overflows"))?;
    if body.len() < need {
        return Err(fmt("data shorter than its shape"));
    }
    let chunks = body[..need].chunks_exact(size.max(1));
    let data = match (kind, size) {
        ('f', 4) => ArrayData::Float(
            chunks
                .map(|c| f32::from_le_bytes(c.try_into().unwrap_or([0; 4])) as f64)
                .collect(),
        ),
        ('f', 8) => ArrayData::Float(
            chunks
                .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                .collect(),
        ),
        ('i', 1) => ArrayData::Int(chunks.map(|c| c[0] as i8 as i64).collect()),
        ('u', 1) | ('b', 1) => ArrayData::Int(chunks.map(|c| c[0] as i64).collect()),
        ('i', 2) => ArrayData::Int(chunks.map(|c| i16::from_le_bytes([c[0], c[1]]) as i64).collect()),
        ('u', 2) => ArrayData::Int(chunks.map(|c| u16::from_le_bytes([c[0], c[1]]) as i64).collect()),
        ('i', 4) => ArrayData::Int(
            chunks
                .map(|c| i32::from_le_bytes(c.try_into().unwrap_or([0; 4])) as i64)
                .collect(),
        ),
        ('u', 4) => ArrayData::Int(
            chunks
                .map(|c| u32::from_le_bytes(c.try_into().unwrap_or([0; 4])) as i64)
                .collect(),
        ),
        ('i', 8) => ArrayData::Int(
            chunks
                .map(|c| i64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                .collect(),
        ),
        ('u', 8) => ArrayData::Int(
            chunks
                .map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as i64)
                .collect(),
        ),
        ('S', _) => ArrayData::Text(
            chunks
                .map(|c| String::from_utf8_lossy(c).trim_end_matches('\0').to_string())
                .collect(),
        ),
        ('U', n) if n > 0 => {
            let need4 = count.checked_mul(n * 4).ok_or_else(|| fmt("shape overflows"))?;
            let raw = body
                .get(..need4)
                .ok_or_else(|| fmt("data shorter than its shape"))?;
            ArrayData::Text(
                raw.chunks_exact(n * 4)
                    .map(|c| {
                        c.chunks_exact(4)
                            .filter_map(|u| char::from_u32(u32::from_le_bytes([u[0], u[1], u[2], u[3]])))
                            .filter(|&ch| ch != '\0')
                            .collect()
                    })
                    .collect(),
            )
        }
        _ => return Err(dtype_err()),
    };
    let mut array = Array { shape, data };
    if fortran && array.shape.len() > 1 {
        array = fortran_to_c(array);
    }
    Ok(array)
}

fn fortran_to_c(a: Array) -> Array {
    let shape = a.shape.clone();
    let n = a.len();
    let reorder = |src_index: &dyn Fn(usize) -> usize| -> Vec<usize> { (0..n).map(src_index).collect() };
    // C index -> multi-index -> Fortran linear index.
    let idx = reorder(&|c| {
        let mut rem = c;
        let mut f = 0;
        let mut stride = 1;
        let mut multi = vec![0; shape.len()];
        for d in (0..shape.len()).rev() {
            multi[d] = rem % shape[d];
            rem /= shape[d];
        }
        for d in 0..shape.len() {
            f += multi[d] * stride;
            stride *= shape[d];
        }
        f
    });
    let data = match a.data {
        ArrayData::Float(v) => ArrayData::Float(idx.iter().map(|&i| v[i]).collect()),
        ArrayData::Int(v) => ArrayData::Int(idx.iter().map(|&i| v[i]).collect()),
        ArrayData::Text(v) => ArrayData::Text(idx.iter().map(|&i| v[i].clone()).collect()),
    };
    Array { shape, data }
}

fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pat_a = format!("'{key}':");
    let pat_b = format!("\"{key}\":");
    let pos = header
        .find(&pat_a)
        .map(|p| p + pat_a.len())
        .or_else(|| header.find(&pat_b).map(|p| p + pat_b.len()))?;
    Some(header[pos..].trim_start())
}

/// All arrays of an .npz archive by key (the member name without `.npy`). Refuses members past `max_bytes`
/// uncompressed in total, so a hostile file cannot exhaust memory.
pub fn read_npz<R: Read + Seek>(reader: R, max_bytes: u64) -> Result<HashMap<String, Array>, NpyError> {
    let mut zip = zip::ZipArchive::new(reader).map_err(|e| NpyError::Archive(e.to_string()))?;
    let mut out = HashMap::new();
    let mut total: u64 = 0;
    for i in 0..zip.len() {
        let mut entry = zip.by_index(i).map_err(|e| NpyError::Archive(e.to_string()))?;
        let name = entry
            .name()
            .map_err(|e| NpyError::Archive(e.to_string()))?
            .to_string();
        let Some(key) = name.strip_suffix(".npy") else {
            continue;
        };
        let key = key.to_string();
        total = total.saturating_add(entry.size());
        if total > max_bytes {
            return Err(NpyError::Archive(format!(
                "more than {max_bytes} bytes uncompressed"
            )));
        }
        let mut bytes = Vec::with_capacity(entry.size().min(max_bytes) as usize);
        (&mut entry)
            .take(max_bytes + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| NpyError::Io(name.clone(), e))?;
        let array = parse_npy(&key, &bytes)?;
        out.insert(key, array);
    }
    Ok(out)
}

/// Encodes an f32 array as .npy bytes (C order); used by tests and by exporters of SMPL-layout files.
pub fn encode_npy_f32(shape: &[usize], data: &[f32]) -> Vec<u8> {
    encode(
        shape,
        "<f4",
        &data.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>(),
    )
}

/// Encodes an i32 array as .npy bytes (C order).
pub fn encode_npy_i32(shape: &[usize], data: &[i32]) -> Vec<u8> {
    encode(
        shape,
        "<i4",
        &data.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>(),
    )
}

/// Encodes a u8 array as .npy bytes (C order).
pub fn encode_npy_u8(shape: &[usize], data: &[u8]) -> Vec<u8> {
    encode(shape, "|u1", data)
}

fn encode(shape: &[usize], descr: &str, body: &[u8]) -> Vec<u8> {
    let shape_text = match shape.len() {
        1 => format!("({},)", shape[0]),
        _ => format!(
            "({})",
            shape.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", ")
        ),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_text}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(body);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f32_and_i32_round_trip() {
        let a = parse_npy("a", &encode_npy_f32(&[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.5])).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.to_f64("a").unwrap(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.5]);
        let b = parse_npy("b", &encode_npy_i32(&[3], &[-1, 0, 7])).unwrap();
        assert_eq!(b.to_i64("b").unwrap(), vec![-1, 0, 7]);
        assert!(b.expect_shape("b", &[Some(3)]).is_ok());
        assert!(b.expect_shape("b", &[Some(2)]).is_err());
    }

    #[test]
    fn fortran_order_is_transposed_to_c() {
        let mut bytes = encode_npy_f32(&[2, 3], &[1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
        let at = bytes.windows(5).position(|w| w == b"False").unwrap();
        bytes[at..at + 5].copy_from_slice(b"True ");
        let a = parse_npy("a", &bytes).unwrap();
        assert_eq!(a.to_f64("a").unwrap(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        assert!(parse_npy("x", b"hello").is_err());
        let mut bytes = encode_npy_f32(&[1000], &[1.0; 4]);
        bytes.truncate(bytes.len());
        assert!(parse_npy("x", &bytes).is_err());
    }

    #[test]
    fn nan_is_reported_with_its_key() {
        let a = parse_npy("betas", &encode_npy_f32(&[2], &[0.0, f32::NAN])).unwrap();
        let e = a.to_f32_finite("betas").unwrap_err().to_string();
        assert!(e.contains("betas") && e.contains("element 1"), "{e}");
    }
}
