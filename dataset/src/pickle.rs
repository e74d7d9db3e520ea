//! Python pickles (protocol 3) of the values a Ravens / CLIPort episode file
//! holds: `None`, booleans, integers, floats, strings, tuples, lists, dicts
//! and numpy arrays. Written by hand because the Rust pickle crates stop at
//! plain Python values, and the Ravens loaders need numpy arrays exactly as
//! numpy pickles them (`_reconstruct` then `__setstate__`); the opcodes are
//! the ones `pickletools.optimize(pickle.dumps(x, protocol=3))` leaves.

use std::io::{self, Write};

/// A numpy element type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    /// `uint8`.
    U8,
    /// `float32`, little-endian.
    F32,
}

/// A Python value.
#[derive(Clone, Debug, PartialEq)]
pub enum Py {
    /// `None`.
    None,
    /// `True` / `False`.
    Bool(bool),
    /// `int`.
    Int(i64),
    /// `float`.
    Float(f64),
    /// `str`.
    Str(String),
    /// `tuple`.
    Tuple(Vec<Py>),
    /// `list`.
    List(Vec<Py>),
    /// `dict`, in insertion order.
    Dict(Vec<(Py, Py)>),
    /// A C-ordered `numpy.ndarray`: `data` holds the elements' bytes
    /// (little-endian), `shape`'s product of them.
    Array {
        /// Element type.
        dtype: Dtype,
        /// Dimensions.
        shape: Vec<usize>,
        /// Element bytes.
        data: Vec<u8>,
    },
}

impl Py {
    /// A `str`.
    pub fn str(s: impl Into<String>) -> Py {
        Py::Str(s.into())
    }

    /// A dict with string keys.
    pub fn dict<'a>(items: impl IntoIterator<Item = (&'a str, Py)>) -> Py {
        Py::Dict(items.into_iter().map(|(k, v)| (Py::str(k), v)).collect())
    }
}

const PROTO: u8 = 0x80;
const STOP: u8 = b'.';
const NONE: u8 = b'N';
const NEWTRUE: u8 = 0x88;
const NEWFALSE: u8 = 0x89;
const BININT1: u8 = b'K';
const BININT2: u8 = b'M';
const BININT: u8 = b'J';
const LONG1: u8 = 0x8a;
const BINFLOAT: u8 = b'G';
const BINUNICODE: u8 = b'X';
const SHORT_BINBYTES: u8 = b'C';
const BINBYTES: u8 = b'B';
const MARK: u8 = b'(';
const TUPLE: u8 = b't';
const EMPTY_TUPLE: u8 = b')';
const TUPLE1: u8 = 0x85;
const TUPLE2: u8 = 0x86;
const TUPLE3: u8 = 0x87;
const EMPTY_LIST: u8 = b']';
const APPENDS: u8 = b'e';
const EMPTY_DICT: u8 = b'}';
const SETITEMS: u8 = b'u';
const GLOBAL: u8 = b'c';
const REDUCE: u8 = b'R';
const BUILD: u8 = b'b';

/// Writes `value` as one pickle (protocol 3) to `out`.
pub fn write(value: &Py, out: &mut impl Write) -> io::Result<()> {
    out.write_all(&[PROTO, 3])?;
    value_to(value, out)?;
    out.write_all(&[STOP])
}

/// `value` as the bytes of one pickle.
pub fn to_vec(value: &Py) -> Vec<u8> {
    let mut out = Vec::new();
    // Writing to a Vec cannot fail.
    let _ = write(value, &mut out);
    out
}

fn value_to(value: &Py, out: &mut impl Write) -> io::Result<()> {
    match value {
        Py::None => out.write_all(&[NONE]),
        Py::Bool(b) => out.write_all(&[if *b { NEWTRUE } else { NEWFALSE }]),
        Py::Int(i) => int_to(*i, out),
        Py::Float(f) => {
            out.write_all(&[BINFLOAT])?;
            out.write_all(&f.to_be_bytes())
        }
        Py::Str(s) => {
            out.write_all(&[BINUNICODE])?;
            out.write_all(&len32(s.len())?)?;
            out.write_all(s.as_bytes())
        }
        Py::Tuple(items) => tuple_to(items, out),
        Py::List(items) => {
            out.write_all(&[EMPTY_LIST])?;
            if !items.is_empty() {
                out.write_all(&[MARK])?;
                for item in items {
                    value_to(item, out)?;
                }
                out.write_all(&[APPENDS])?;
            }
            Ok(())
        }
        Py::Dict(items) => {
            out.write_all(&[EMPTY_DICT])?;
            if !items.is_empty() {
                out.write_all(&[MARK])?;
                for (k, v) in items {
                    value_to(k, out)?;
                    value_to(v, out)?;
                }
                out.write_all(&[SETITEMS])?;
            }
            Ok(())
        }
        Py::Array { dtype, shape, data } => array_to(*dtype, shape, data, out),
    }
}

fn int_to(i: i64, out: &mut impl Write) -> io::Result<()> {
    if let Ok(small) = u8::try_from(i) {
        out.write_all(&[BININT1, small])
    } else if let Ok(half) = u16::try_from(i) {
        out.write_all(&[BININT2])?;
        out.write_all(&half.to_le_bytes())
    } else if let Ok(word) = i32::try_from(i) {
        out.write_all(&[BININT])?;
        out.write_all(&word.to_le_bytes())
    } else {
        // Two's complement, little-endian, as few bytes as keep the sign.
        let mut bytes = i.to_le_bytes().to_vec();
        while bytes.len() > 1 {
            let top = bytes[bytes.len() - 1];
            let next_sign = bytes[bytes.len() - 2] & 0x80;
            if (top == 0 && next_sign == 0) || (top == 0xff && next_sign != 0) {
                bytes.pop();
            } else {
                break;
            }
        }
        out.write_all(&[LONG1, bytes.len() as u8])?;
        out.write_all(&bytes)
    }
}

fn tuple_to(items: &[Py], out: &mut impl Write) -> io::Result<()> {
    let short = [EMPTY_TUPLE, TUPLE1, TUPLE2, TUPLE3];
    if items.len() > 3 {
        out.write_all(&[MARK])?;
    }
    for item in items {
        value_to(item, out)?;
    }
    out.write_all(&[*short.get(items.len()).unwrap_or(&TUPLE)])
}

fn bytes_to(data: &[u8], out: &mut impl Write) -> io::Result<()> {
    match u8::try_from(data.len()) {
        Ok(n) => out.write_all(&[SHORT_BINBYTES, n])?,
        Err(_) => {
            out.write_all(&[BINBYTES])?;
            out.write_all(&len32(data.len())?)?;
        }
    }
    out.write_all(data)
}

fn global_to(module: &str, name: &str, out: &mut impl Write) -> io::Result<()> {
    out.write_all(&[GLOBAL])?;
    out.write_all(format!("{module}\n{name}\n").as_bytes())
}

/// As numpy pickles an array: `_reconstruct(ndarray, (0,), b'b')`, then
/// `__setstate__((1, shape, dtype, False, data))`. The module is
/// `numpy.core.multiarray`, which numpy 1.x (CLIPort's) and 2.x both load.
fn array_to(dtype: Dtype, shape: &[usize], data: &[u8], out: &mut impl Write) -> io::Result<()> {
    let (code, order) = match dtype {
        Dtype::U8 => ("u1", "|"),
        Dtype::F32 => ("f4", "<"),
    };
    let width = match dtype {
        Dtype::U8 => 1,
        Dtype::F32 => 4,
    };
    if shape.iter().product::<usize>() * width != data.len() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "an array of shape {shape:?} ({code}) holds {} bytes, not {}",
                shape.iter().product::<usize>() * width,
                data.len()
            ),
        ));
    }
    global_to("numpy.core.multiarray", "_reconstruct", out)?;
    global_to("numpy", "ndarray", out)?;
    tuple_to(&[Py::Int(0)], out)?;
    bytes_to(b"b", out)?;
    out.write_all(&[TUPLE3, REDUCE, MARK])?;
    int_to(1, out)?;
    let dims: Vec<Py> = shape.iter().map(|&d| Py::Int(d as i64)).collect();
    tuple_to(&dims, out)?;
    // The dtype: dtype(code, False, True), then its state.
    global_to("numpy", "dtype", out)?;
    tuple_to(&[Py::str(code), Py::Bool(false), Py::Bool(true)], out)?;
    out.write_all(&[REDUCE])?;
    tuple_to(
        &[
            Py::Int(3),
            Py::str(order),
            Py::None,
            Py::None,
            Py::None,
            Py::Int(-1),
            Py::Int(-1),
            Py::Int(0),
        ],
        out,
    )?;
    out.write_all(&[BUILD])?;
    value_to(&Py::Bool(false), out)?;
    bytes_to(data, out)?;
    out.write_all(&[TUPLE, BUILD])
}

fn len32(n: usize) -> io::Result<[u8; 4]> {
    u32::try_from(n).map(u32::to_le_bytes).map_err(|_| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{n} bytes do not fit one protocol-3 pickle item (4 GiB at most)"),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    // Expected bytes: `pickletools.optimize(pickle.dumps(x, protocol=3))`
    // from CPython 3.11 and numpy 2.4 (`numpy._core` renamed `numpy.core`).

    #[test]
    fn plain_values_pickle_as_python_does() {
        // {'a': [1, -2, 70000, 2**40], 'b': (1.5, None, True), 'c': 'é', 'd': ()}
        let value = Py::dict([
            (
                "a",
                Py::List(vec![
                    Py::Int(1),
                    Py::Int(-2),
                    Py::Int(70000),
                    Py::Int(1 << 40),
                ]),
            ),
            (
                "b",
                Py::Tuple(vec![Py::Float(1.5), Py::None, Py::Bool(true)]),
            ),
            ("c", Py::str("é")),
            ("d", Py::Tuple(vec![])),
        ]);
        assert_eq!(to_vec(&Py::Int(256)), b"\x80\x03M\x00\x01.");
        assert_eq!(
            to_vec(&Py::Int(-(1 << 40))),
            b"\x80\x03\x8a\x06\x00\x00\x00\x00\x00\xff."
        );
        assert_eq!(
            to_vec(&Py::Tuple((1..=4).map(Py::Int).collect())),
            b"\x80\x03(K\x01K\x02K\x03K\x04t."
        );
        let expected: &[u8] = b"\x80\x03}(X\x01\x00\x00\x00a](K\x01J\xfe\xff\xff\xffJp\x11\x01\x00\x8a\x06\x00\x00\x00\x00\x00\x01eX\x01\x00\x00\x00bG?\xf8\x00\x00\x00\x00\x00\x00N\x88\x87X\x01\x00\x00\x00cX\x02\x00\x00\x00\xc3\xa9X\x01\x00\x00\x00d)u.";
        assert_eq!(to_vec(&value), expected);
    }

    #[test]
    fn arrays_pickle_as_numpy_does() {
        // np.arange(6, dtype=np.uint8).reshape(2, 3)
        let bytes = Py::Array {
            dtype: Dtype::U8,
            shape: vec![2, 3],
            data: vec![0, 1, 2, 3, 4, 5],
        };
        let expected: &[u8] = b"\x80\x03cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\nK\x00\x85C\x01b\x87R(K\x01K\x02K\x03\x86cnumpy\ndtype\nX\x02\x00\x00\x00u1\x89\x88\x87R(K\x03X\x01\x00\x00\x00|NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tb\x89C\x06\x00\x01\x02\x03\x04\x05tb.";
        assert_eq!(to_vec(&bytes), expected);
        // np.array([1.0, -0.5], dtype=np.float32)
        let mut data = 1.0f32.to_le_bytes().to_vec();
        data.extend((-0.5f32).to_le_bytes());
        let floats = Py::Array {
            dtype: Dtype::F32,
            shape: vec![2],
            data,
        };
        let expected: &[u8] = b"\x80\x03cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\nK\x00\x85C\x01b\x87R(K\x01K\x02\x85cnumpy\ndtype\nX\x02\x00\x00\x00f4\x89\x88\x87R(K\x03X\x01\x00\x00\x00<NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tb\x89C\x08\x00\x00\x80?\x00\x00\x00\xbftb.";
        assert_eq!(to_vec(&floats), expected);
    }

    #[test]
    fn an_array_whose_bytes_do_not_fit_its_shape_is_refused() {
        let bad = Py::Array {
            dtype: Dtype::F32,
            shape: vec![3],
            data: vec![0; 8],
        };
        let err = write(&bad, &mut Vec::new()).unwrap_err();
        assert!(err.to_string().contains("holds 12 bytes, not 8"), "{err}");
    }
}
