//! Python pickles: a small reader (a pickle virtual machine for the subset Python writes for
//! plain data and numpy arrays) and a writer for the same subset.
//!
//! What the reader understands: protocols 0-5; None, bool, int (up to 64 bits), float, str,
//! bytes, bytearray, list, tuple, dict, set; numpy arrays (`numpy.core.multiarray._reconstruct`
//! or `numpy._core.multiarray._reconstruct`, as `ndarray.__reduce__` writes them, and the
//! protocol-5 `_frombuffer` form with in-band buffers) of bool, integer and float dtypes in
//! either byte order and C or Fortran order; numpy scalars (`multiarray.scalar`); the
//! `_codecs.encode` wrapper protocol 2 uses for bytes; `collections.OrderedDict`. Anything else
//! (class instances, persistent ids, out-of-band buffers) is an error that names the opcode or
//! the class, never arbitrary code: this reader only builds data.
//!
//! The writer ([`to_bytes`]) emits protocol 3 with numpy arrays in the
//! `numpy.core.multiarray._reconstruct` form, which numpy 1.x and 2.x both load (numpy 2 keeps
//! that name importable for old pickles) and which Python 3.0+ reads.

use std::collections::HashMap;
use std::path::Path;

use crate::error::{DataError, Result};

/// A decoded pickle value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Bytes(Vec<u8>),
    List(Vec<Value>),
    Tuple(Vec<Value>),
    /// A dict as its (key, value) pairs in insertion order.
    Dict(Vec<(Value, Value)>),
    /// A numpy array converted to f64.
    Array(NdArray),
}

/// A numpy array of a numeric dtype, converted to f64, in C (row-major) order.
#[derive(Debug, Clone, PartialEq)]
pub struct NdArray {
    /// The array's shape (`()` for a 0-d array).
    pub shape: Vec<usize>,
    /// The numpy dtype it had, e.g. `"<f8"`, `"<f4"`, `"|u1"`.
    pub dtype: String,
    /// `(prod(shape),)` the values, row-major.
    pub data: Vec<f64>,
}

impl Value {
    /// A short name of the value's type for error messages (`"str"`, `"ndarray (4, 4)"` ...).
    pub fn type_name(&self) -> String {
        match self {
            Value::None => "None".into(),
            Value::Bool(_) => "bool".into(),
            Value::Int(_) => "int".into(),
            Value::Float(_) => "float".into(),
            Value::Str(_) => "str".into(),
            Value::Bytes(_) => "bytes".into(),
            Value::List(_) => "list".into(),
            Value::Tuple(_) => "tuple".into(),
            Value::Dict(_) => "dict".into(),
            Value::Array(a) => format!("ndarray {:?} {}", a.shape, a.dtype),
        }
    }

    /// The value of `key` in a dict with string keys.
    pub fn get(&self, key: &str) -> Option<&Value> {
        match self {
            Value::Dict(items) => items
                .iter()
                .find(|(k, _)| matches!(k, Value::Str(s) if s == key))
                .map(|(_, v)| v),
            _ => None,
        }
    }

    /// A number as f64: float, int, bool or a 0-d / one-element array.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Value::Float(x) => Some(*x),
            Value::Int(i) => Some(*i as f64),
            Value::Bool(b) => Some(f64::from(u8::from(*b))),
            Value::Array(a) if a.data.len() == 1 => Some(a.data[0]),
            _ => None,
        }
    }
}

/// Reads and decodes a pickle file; errors name the file and the byte offset.
pub fn read_file(path: impl AsRef<Path>) -> Result<Value> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| DataError::Io {
        path: path.to_owned(),
        source,
    })?;
    from_bytes(&bytes).map_err(|(offset, reason)| DataError::Pickle {
        path: path.to_owned(),
        offset,
        reason,
    })
}

/// Decodes pickle bytes; the error is (byte offset, reason).
pub fn from_bytes(bytes: &[u8]) -> std::result::Result<Value, (usize, String)> {
    let mut vm = Machine {
        input: bytes,
        pos: 0,
        arena: Vec::new(),
        stack: Vec::new(),
        marks: Vec::new(),
        memo: HashMap::new(),
        budget: std::cell::Cell::new(
            BUDGET_BASE.saturating_add(bytes.len().saturating_mul(BUDGET_PER_BYTE)),
        ),
    };
    vm.run()
}

/// The module-level names this reader can call.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Known {
    Reconstruct,
    NdArrayClass,
    DTypeClass,
    Scalar,
    FromBuffer,
    CodecsEncode,
    OrderedDict,
}

fn known_global(module: &str, name: &str) -> Option<Known> {
    let numpy_core = matches!(
        module,
        "numpy.core.multiarray" | "numpy._core.multiarray" | "numpy.core" | "numpy._core"
    );
    let numpy_numeric = matches!(module, "numpy.core.numeric" | "numpy._core.numeric");
    Some(match (module, name) {
        (_, "_reconstruct") if numpy_core => Known::Reconstruct,
        (_, "scalar") if numpy_core => Known::Scalar,
        (_, "_frombuffer") if numpy_numeric => Known::FromBuffer,
        ("numpy", "ndarray") => Known::NdArrayClass,
        ("numpy", "dtype") => Known::DTypeClass,
        ("_codecs", "encode") => Known::CodecsEncode,
        ("collections", "OrderedDict") => Known::OrderedDict,
        _ => return None,
    })
}

/// A numpy dtype: kind letter ('f', 'i', 'u', 'b'), item size in bytes and byte order.
#[derive(Debug, Clone, PartialEq)]
struct DType {
    kind: char,
    size: usize,
    big_endian: bool,
}

impl DType {
    /// Parses a dtype string such as `"f8"`, `"<f4"`, `">i2"`, `"u1"`, `"b1"`, `"?"`.
    fn parse(text: &str) -> std::result::Result<Self, String> {
        let (big_endian, rest) = match text.as_bytes().first() {
            Some(b'>') => (true, &text[1..]),
            Some(b'<' | b'=' | b'|') => (false, &text[1..]),
            _ => (false, text),
        };
        let (kind, size) = match rest {
            "?" => ('b', 1),
            _ => {
                let mut chars = rest.chars();
                let kind = chars.next().unwrap_or(' ');
                let size: usize = chars
                    .as_str()
                    .parse()
                    .map_err(|_| format!("unsupported numpy dtype '{text}'"))?;
                (kind, size)
            }
        };
        let ok = match kind {
            'f' => matches!(size, 4 | 8),
            'i' | 'u' => matches!(size, 1 | 2 | 4 | 8),
            'b' => size == 1,
            _ => false,
        };
        if !ok {
            return Err(format!(
                "unsupported numpy dtype '{text}' (only bool, integer and float arrays)"
            ));
        }
        Ok(Self {
            kind,
            size,
            big_endian,
        })
    }

    fn name(&self) -> String {
        let order = if self.size == 1 {
            '|'
        } else if self.big_endian {
            '>'
        } else {
            '<'
        };
        format!("{order}{}{}", self.kind, self.size)
    }

    /// Decodes `count` items from raw bytes to f64.
    fn decode(&self, raw: &[u8], count: usize) -> std::result::Result<Vec<f64>, String> {
        if count.checked_mul(self.size) != Some(raw.len()) {
            return Err(format!(
                "array data holds {} bytes, its shape and dtype {} need {count} items of {} bytes",
                raw.len(),
                self.name(),
                self.size
            ));
        }
        Ok(raw
            .chunks_exact(self.size)
            .map(|c| self.decode_one(c))
            .collect())
    }

    fn decode_one(&self, c: &[u8]) -> f64 {
        let mut b = [0u8; 8];
        b[..self.size].copy_from_slice(c);
        if self.big_endian {
            b[..self.size].reverse();
        }
        match (self.kind, self.size) {
            ('f', 4) => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            ('f', _) => f64::from_le_bytes(b),
            ('i', n) => {
                // Sign-extend the n-byte little-endian integer.
                let shift = 64 - 8 * n as u32;
                ((i64::from_le_bytes(b) << shift) >> shift) as f64
            }
            ('u', _) => u64::from_le_bytes(b) as f64,
            _ => f64::from(u8::from(b[0] != 0)),
        }
    }
}

const MAX_DIMS: usize = 32;
/// Deepest nesting converted to a [`Value`] (also stops self-referencing containers).
const MAX_NESTING: usize = 256;
/// The conversion budget of a pickle, in values (one per object, per array item and per 8
/// bytes of str / bytes) made: this much plus [`BUDGET_PER_BYTE`] per input byte. Plain data
/// needs about one value per input byte; the memo can share one object many times over (a
/// list holding the same list twice, 30 levels deep, is 2^30 values from 100 bytes), which
/// this bound turns into an error instead of an exponential time and memory bomb.
const BUDGET_BASE: usize = 1 << 20;
const BUDGET_PER_BYTE: usize = 16;

/// An object of the machine. Containers refer to other objects by arena index, so that a
/// memoised object that is later filled (APPENDS, SETITEMS, BUILD) is the same object
/// wherever the memo brings it back, as in Python.
#[derive(Debug, Clone)]
enum Obj {
    /// An immutable leaf: None, bool, int, float, str, bytes.
    Leaf(Value),
    List(Vec<usize>),
    Tuple(Vec<usize>),
    Dict(Vec<(usize, usize)>),
    /// A module-level name (class or function) from GLOBAL / STACK_GLOBAL.
    Global(Known),
    /// A `numpy.dtype`; BUILD sets its byte order.
    DType(DType),
    /// An array from `_reconstruct`: empty until its BUILD state arrives.
    Array(Option<NdArray>),
}

struct Machine<'a> {
    input: &'a [u8],
    pos: usize,
    /// Every object made so far; the stack and the memo hold indices into it.
    arena: Vec<Obj>,
    stack: Vec<usize>,
    marks: Vec<usize>,
    memo: HashMap<u64, usize>,
    /// What is left of the conversion budget (see [`BUDGET_BASE`]).
    budget: std::cell::Cell<usize>,
}

type Step<T> = std::result::Result<T, String>;

impl<'a> Machine<'a> {
    fn run(&mut self) -> std::result::Result<Value, (usize, String)> {
        loop {
            let at = self.pos;
            match self.step() {
                Ok(true) => {}
                Ok(false) => break,
                Err(reason) => return Err((at, reason)),
            }
        }
        let at = self.pos;
        let top = self
            .stack
            .pop()
            .ok_or((at, "STOP with an empty stack".to_owned()))?;
        self.to_value(top, 0).map_err(|r| (at, r))
    }

    /// Converts an object (recursively) into a plain value.
    fn to_value(&self, index: usize, depth: usize) -> Step<Value> {
        if depth > MAX_NESTING {
            return Err(format!(
                "nesting deeper than {MAX_NESTING} (or a container that holds itself)"
            ));
        }
        let cost = match &self.arena[index] {
            Obj::Leaf(Value::Str(s)) => 1 + s.len() / 8,
            Obj::Leaf(Value::Bytes(b)) => 1 + b.len() / 8,
            Obj::Array(Some(array)) => 1 + array.data.len(),
            _ => 1,
        };
        let left = self.budget.get().checked_sub(cost).ok_or_else(|| {
            "the pickle expands to far more values than its size (objects shared through the \
             memo over and over)"
                .to_owned()
        })?;
        self.budget.set(left);
        let all = |items: &[usize]| -> Step<Vec<Value>> {
            items.iter().map(|&i| self.to_value(i, depth + 1)).collect()
        };
        Ok(match &self.arena[index] {
            Obj::Leaf(v) => v.clone(),
            Obj::List(items) => Value::List(all(items)?),
            Obj::Tuple(items) => Value::Tuple(all(items)?),
            Obj::Dict(items) => Value::Dict(
                items
                    .iter()
                    .map(|&(k, v)| Ok((self.to_value(k, depth + 1)?, self.to_value(v, depth + 1)?)))
                    .collect::<Step<_>>()?,
            ),
            Obj::Array(Some(array)) => Value::Array(array.clone()),
            Obj::Array(None) => return Err("a numpy array without its data (BUILD missing)".into()),
            Obj::Global(k) => return Err(format!("{k:?} is a class or function, not data")),
            Obj::DType(_) => return Err("a bare numpy dtype is not data".into()),
        })
    }

    fn take(&mut self, n: usize) -> Step<&'a [u8]> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.input.len())
            .ok_or_else(|| {
                format!(
                    "the file is truncated: {n} more bytes needed, {} left",
                    self.input.len() - self.pos
                )
            })?;
        let s = &self.input[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn u8(&mut self) -> Step<u8> {
        Ok(self.take(1)?[0])
    }

    fn u16(&mut self) -> Step<u16> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    fn u32(&mut self) -> Step<u32> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self) -> Step<u64> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }

    fn len_u64(&mut self) -> Step<usize> {
        usize::try_from(self.u64()?).map_err(|_| "length does not fit in memory".to_owned())
    }

    /// A line of bytes (protocol 0 arguments), without its '\n' (or "\r\n").
    fn line_bytes(&mut self) -> Step<&'a [u8]> {
        let rest = &self.input[self.pos..];
        let n = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or("the file is truncated inside a text argument")?;
        self.pos += n + 1;
        let line = &rest[..n];
        Ok(line.strip_suffix(b"\r").unwrap_or(line))
    }

    /// A text line (protocol 0 arguments), without its '\n'.
    fn line(&mut self) -> Step<&'a str> {
        let line = self.line_bytes()?;
        std::str::from_utf8(line).map_err(|_| "a text argument is not UTF-8".to_owned())
    }

    fn utf8(&mut self, n: usize) -> Step<Value> {
        let b = self.take(n)?;
        String::from_utf8(b.to_vec())
            .map(Value::Str)
            .map_err(|_| "a str is not valid UTF-8".to_owned())
    }

    /// Adds an object to the arena and pushes it.
    fn push_obj(&mut self, obj: Obj) {
        self.arena.push(obj);
        self.stack.push(self.arena.len() - 1);
    }

    fn push(&mut self, v: Value) {
        self.push_obj(Obj::Leaf(v));
    }

    fn pop(&mut self) -> Step<usize> {
        let floor = self.marks.last().copied().unwrap_or(0);
        if self.stack.len() <= floor {
            return Err("stack underflow".into());
        }
        self.stack.pop().ok_or_else(|| "stack underflow".into())
    }

    /// Pops everything above the topmost MARK.
    fn pop_mark(&mut self) -> Step<Vec<usize>> {
        let mark = self.marks.pop().ok_or("no MARK on the stack")?;
        Ok(self.stack.split_off(mark))
    }

    fn top(&self) -> Step<usize> {
        self.stack
            .last()
            .copied()
            .ok_or_else(|| "stack underflow".into())
    }

    fn memo_put(&mut self, key: u64) -> Step<()> {
        let top = self.top()?;
        self.memo.insert(key, top);
        Ok(())
    }

    fn memo_get(&mut self, key: u64) -> Step<()> {
        let index = *self
            .memo
            .get(&key)
            .ok_or_else(|| format!("memo entry {key} is missing"))?;
        self.stack.push(index);
        Ok(())
    }

    /// Executes one opcode; `Ok(false)` at STOP.
    fn step(&mut self) -> Step<bool> {
        let op = self.u8()?;
        match op {
            0x80 => {
                let proto = self.u8()?;
                if proto > 5 {
                    return Err(format!("pickle protocol {proto} is newer than 5"));
                }
            }
            0x95 => {
                self.u64()?; // FRAME: a size hint only
            }
            b'.' => return Ok(false),
            b'(' => self.marks.push(self.stack.len()),
            b'0' => {
                self.pop()?;
            }
            b'1' => {
                self.pop_mark()?;
            }
            b'2' => {
                let top = self.top()?;
                self.stack.push(top);
            }
            b'N' => self.push(Value::None),
            0x88 => self.push(Value::Bool(true)),
            0x89 => self.push(Value::Bool(false)),
            b'I' => {
                let v = match self.line()? {
                    "00" => Value::Bool(false),
                    "01" => Value::Bool(true),
                    t => Value::Int(t.parse().map_err(|_| format!("INT '{t}' is not an int"))?),
                };
                self.push(v);
            }
            b'L' => {
                let t = self.line()?;
                let t = t.strip_suffix('L').unwrap_or(t);
                let v = t
                    .parse()
                    .map_err(|_| format!("LONG '{t}' is not an int of 64 bits"))?;
                self.push(Value::Int(v));
            }
            b'J' => {
                let v = self.u32()? as i32;
                self.push(Value::Int(i64::from(v)));
            }
            b'K' => {
                let v = self.u8()?;
                self.push(Value::Int(i64::from(v)));
            }
            b'M' => {
                let v = self.u16()?;
                self.push(Value::Int(i64::from(v)));
            }
            0x8a => {
                let n = usize::from(self.u8()?);
                self.long(n)?;
            }
            0x8b => {
                let n = self.u32()? as usize;
                self.long(n)?;
            }
            b'F' => {
                let t = self.line()?;
                let v = t
                    .trim()
                    .parse()
                    .map_err(|_| format!("FLOAT '{t}' is not a number"))?;
                self.push(Value::Float(v));
            }
            b'G' => {
                let b = self.take(8)?;
                let mut a = [0u8; 8];
                a.copy_from_slice(b);
                self.push(Value::Float(f64::from_be_bytes(a)));
            }
            b'S' => {
                let t = self.line()?;
                let inner = t
                    .strip_prefix(['\'', '"'])
                    .and_then(|s| s.strip_suffix(['\'', '"']))
                    .ok_or_else(|| format!("STRING {t} is not quoted"))?;
                self.push(Value::Str(inner.to_owned()));
            }
            b'T' => {
                let n = self.u32()? as usize;
                let v = self.py2_string(n)?;
                self.push(v);
            }
            b'U' => {
                let n = usize::from(self.u8()?);
                let v = self.py2_string(n)?;
                self.push(v);
            }
            b'V' => {
                let t = raw_unicode_escape(self.line_bytes()?)?;
                self.push(Value::Str(t));
            }
            b'X' => {
                let n = self.u32()? as usize;
                let v = self.utf8(n)?;
                self.push(v);
            }
            0x8c => {
                let n = usize::from(self.u8()?);
                let v = self.utf8(n)?;
                self.push(v);
            }
            0x8d => {
                let n = self.len_u64()?;
                let v = self.utf8(n)?;
                self.push(v);
            }
            b'B' => {
                let n = self.u32()? as usize;
                let b = self.take(n)?.to_vec();
                self.push(Value::Bytes(b));
            }
            b'C' => {
                let n = usize::from(self.u8()?);
                let b = self.take(n)?.to_vec();
                self.push(Value::Bytes(b));
            }
            0x8e | 0x96 => {
                let n = self.len_u64()?;
                let b = self.take(n)?.to_vec();
                self.push(Value::Bytes(b));
            }
            b']' | 0x8f => self.push_obj(Obj::List(Vec::new())),
            b')' => self.push_obj(Obj::Tuple(Vec::new())),
            b'}' => self.push_obj(Obj::Dict(Vec::new())),
            b'l' | 0x91 => {
                let items = self.pop_mark()?;
                self.push_obj(Obj::List(items));
            }
            b't' => {
                let items = self.pop_mark()?;
                self.push_obj(Obj::Tuple(items));
            }
            0x85..=0x87 => {
                let n = usize::from(op - 0x84);
                let mut items = Vec::with_capacity(n);
                for _ in 0..n {
                    items.push(self.pop()?);
                }
                items.reverse();
                self.push_obj(Obj::Tuple(items));
            }
            b'd' => {
                let items = pairs(self.pop_mark()?)?;
                self.push_obj(Obj::Dict(items));
            }
            b'a' => {
                let v = self.pop()?;
                self.extend_list(vec![v])?;
            }
            b'e' | 0x90 => {
                let items = self.pop_mark()?;
                self.extend_list(items)?;
            }
            b's' => {
                let v = self.pop()?;
                let k = self.pop()?;
                self.extend_dict(vec![(k, v)])?;
            }
            b'u' => {
                let items = pairs(self.pop_mark()?)?;
                self.extend_dict(items)?;
            }
            b'c' => {
                let module = self.line()?.to_owned();
                let name = self.line()?.to_owned();
                self.global(&module, &name)?;
            }
            0x93 => {
                let name = self.pop()?;
                let module = self.pop()?;
                match (&self.arena[module], &self.arena[name]) {
                    (Obj::Leaf(Value::Str(m)), Obj::Leaf(Value::Str(n))) => {
                        let (m, n) = (m.clone(), n.clone());
                        self.global(&m, &n)?
                    }
                    _ => return Err("STACK_GLOBAL needs two str".into()),
                }
            }
            b'R' | 0x81 => {
                let args = self.pop()?;
                let callable = self.pop()?;
                let result = self.reduce(callable, args)?;
                self.push_obj(result);
            }
            b'b' => {
                let state = self.pop()?;
                let target = self.top()?;
                self.build(target, state)?;
            }
            b'p' => {
                let t = self.line()?;
                let key = t
                    .parse()
                    .map_err(|_| format!("PUT '{t}' is not an index"))?;
                self.memo_put(key)?;
            }
            b'q' => {
                let key = u64::from(self.u8()?);
                self.memo_put(key)?;
            }
            b'r' => {
                let key = u64::from(self.u32()?);
                self.memo_put(key)?;
            }
            0x94 => {
                let key = self.memo.len() as u64;
                self.memo_put(key)?;
            }
            b'g' => {
                let t = self.line()?;
                let key = t
                    .parse()
                    .map_err(|_| format!("GET '{t}' is not an index"))?;
                self.memo_get(key)?;
            }
            b'h' => {
                let key = u64::from(self.u8()?);
                self.memo_get(key)?;
            }
            b'j' => {
                let key = u64::from(self.u32()?);
                self.memo_get(key)?;
            }
            other => {
                return Err(format!(
                    "opcode 0x{other:02x} ({}) is not supported: only plain data and numpy \
                     arrays are read",
                    opcode_name(other)
                ))
            }
        }
        Ok(true)
    }

    fn long(&mut self, n: usize) -> Step<()> {
        if n > 8 {
            return Err(format!("an int of {n} bytes does not fit in 64 bits"));
        }
        let b = self.take(n)?;
        let mut a = [0u8; 8];
        a[..n].copy_from_slice(b);
        let v = if n == 0 {
            0
        } else {
            let shift = 64 - 8 * n as u32;
            (i64::from_le_bytes(a) << shift) >> shift
        };
        self.push(Value::Int(v));
        Ok(())
    }

    /// Python 2 `str`: text when it is UTF-8, bytes otherwise.
    fn py2_string(&mut self, n: usize) -> Step<Value> {
        let b = self.take(n)?;
        Ok(match std::str::from_utf8(b) {
            Ok(s) => Value::Str(s.to_owned()),
            Err(_) => Value::Bytes(b.to_vec()),
        })
    }

    fn global(&mut self, module: &str, name: &str) -> Step<()> {
        let known = known_global(module, name).ok_or_else(|| {
            format!(
                "the pickle refers to {module}.{name}; only plain data and numpy arrays are read"
            )
        })?;
        self.push_obj(Obj::Global(known));
        Ok(())
    }

    fn extend_list(&mut self, items: Vec<usize>) -> Step<()> {
        let top = self.top()?;
        match &mut self.arena[top] {
            Obj::List(list) => {
                list.extend(items);
                Ok(())
            }
            other => Err(format!("APPEND(S) onto {}", obj_name(other))),
        }
    }

    fn extend_dict(&mut self, items: Vec<(usize, usize)>) -> Step<()> {
        let top = self.top()?;
        // Keys compare by value (str, int ...), as a dict of plain data does in Python.
        let keys: Vec<Value> = items
            .iter()
            .map(|&(k, _)| self.key_value(k))
            .collect::<Step<_>>()?;
        let existing: Vec<Value> = match &self.arena[top] {
            Obj::Dict(dict) => dict
                .iter()
                .map(|&(k, _)| self.key_value(k))
                .collect::<Step<_>>()?,
            other => return Err(format!("SETITEM(S) onto {}", obj_name(other))),
        };
        let Obj::Dict(dict) = &mut self.arena[top] else {
            return Err("SETITEM(S) onto a non-dict".into());
        };
        let mut existing = existing;
        for ((k, v), key) in items.into_iter().zip(keys) {
            // A repeated key replaces the earlier value.
            match existing.iter().position(|old| *old == key) {
                Some(at) => dict[at].1 = v,
                None => {
                    dict.push((k, v));
                    existing.push(key);
                }
            }
        }
        Ok(())
    }

    /// A dict key as a value: leaves (str, int ...) directly, containers through
    /// [`Self::to_value`] and its budget.
    fn key_value(&self, index: usize) -> Step<Value> {
        match &self.arena[index] {
            Obj::Leaf(v) => Ok(v.clone()),
            _ => self.to_value(index, 0),
        }
    }

    fn leaf(&self, index: usize) -> Option<&Value> {
        match &self.arena[index] {
            Obj::Leaf(v) => Some(v),
            _ => None,
        }
    }

    fn dtype(&self, index: usize) -> Option<&DType> {
        match &self.arena[index] {
            Obj::DType(d) => Some(d),
            _ => None,
        }
    }

    /// The items of a tuple (or list) object.
    fn items(&self, index: usize, what: &str) -> Step<Vec<usize>> {
        match &self.arena[index] {
            Obj::Tuple(items) | Obj::List(items) => Ok(items.clone()),
            other => Err(format!(
                "{what}: expected a tuple, found {}",
                obj_name(other)
            )),
        }
    }

    fn shape(&self, index: usize) -> Step<Vec<usize>> {
        let dims = self.items(index, "array shape")?;
        if dims.len() > MAX_DIMS {
            return Err(format!("array of {} dimensions", dims.len()));
        }
        dims.iter()
            .map(|&d| match self.leaf(d) {
                Some(Value::Int(n)) => {
                    usize::try_from(*n).map_err(|_| format!("array dimension {n}"))
                }
                _ => Err("array shape entry is not a size".to_owned()),
            })
            .collect()
    }

    /// The raw bytes of array data: bytes, or a Python 2 str that decoded as UTF-8 (its
    /// bytes are unchanged).
    fn raw_bytes(&self, index: usize) -> Step<&[u8]> {
        match &self.arena[index] {
            Obj::Leaf(Value::Bytes(b)) => Ok(b),
            Obj::Leaf(Value::Str(s)) => Ok(s.as_bytes()),
            Obj::List(_) => Err("object arrays (dtype=object) are not supported".into()),
            other => Err(format!("array data is {}, not bytes", obj_name(other))),
        }
    }

    /// Calls a known global with its arguments (REDUCE / NEWOBJ).
    fn reduce(&self, callable: usize, args: usize) -> Step<Obj> {
        let Obj::Global(known) = self.arena[callable] else {
            return Err(format!("REDUCE on {}", obj_name(&self.arena[callable])));
        };
        let args = self.items(args, "call arguments")?;
        match known {
            Known::Reconstruct | Known::NdArrayClass => Ok(Obj::Array(None)),
            Known::DTypeClass => match args.first().and_then(|&a| self.leaf(a)) {
                Some(Value::Str(s)) => Ok(Obj::DType(DType::parse(s)?)),
                _ => Err("numpy.dtype needs a dtype string".into()),
            },
            Known::Scalar => {
                let [dtype, raw] = args[..] else {
                    return Err("numpy scalar needs (dtype, bytes)".into());
                };
                let dtype = self.dtype(dtype).ok_or("numpy scalar needs a dtype")?;
                let x = dtype.decode(self.raw_bytes(raw)?, 1)?[0];
                Ok(Obj::Leaf(match dtype.kind {
                    'f' => Value::Float(x),
                    'b' => Value::Bool(x != 0.0),
                    _ => Value::Int(x as i64),
                }))
            }
            // _frombuffer(buffer, dtype, shape, order) of protocol 5.
            Known::FromBuffer => {
                let [raw, dtype, shape, order] = args[..] else {
                    return Err("numpy _frombuffer needs (buffer, dtype, shape, order)".into());
                };
                let dtype = self.dtype(dtype).ok_or("numpy _frombuffer needs a dtype")?;
                let fortran = matches!(self.leaf(order), Some(Value::Str(o)) if o == "F");
                let array = make_array(self.shape(shape)?, dtype, self.raw_bytes(raw)?, fortran)?;
                Ok(Obj::Array(Some(array)))
            }
            Known::CodecsEncode => match args.first().and_then(|&a| self.leaf(a)) {
                // Protocol 2 writes bytes b as _codecs.encode(b.decode('latin1'), 'latin1').
                Some(Value::Str(s)) => Ok(Obj::Leaf(Value::Bytes(
                    s.chars().map(|c| c as u32 as u8).collect(),
                ))),
                _ => Err("_codecs.encode needs a str".into()),
            },
            Known::OrderedDict => Ok(Obj::Dict(Vec::new())),
        }
    }

    /// Applies BUILD state in place: a dtype's byte order, or an array's
    /// `(version, shape, dtype, is_fortran, data)` (the version may be absent).
    fn build(&mut self, target: usize, state: usize) -> Step<()> {
        let state = self.items(state, "BUILD state")?;
        let built = match &self.arena[target] {
            Obj::DType(dtype) => {
                let mut dtype = dtype.clone();
                if let Some(Value::Str(order)) = state.get(1).and_then(|&s| self.leaf(s)) {
                    dtype.big_endian = order == ">";
                }
                Obj::DType(dtype)
            }
            Obj::Array(None) => {
                let fields = if state.len() == 5 {
                    &state[1..]
                } else {
                    &state[..]
                };
                let [shape, dtype, fortran, raw] = fields[..] else {
                    return Err(
                        "array state is not (version, shape, dtype, is_fortran, data)".into(),
                    );
                };
                let dtype = self.dtype(dtype).ok_or("array state without a dtype")?;
                let fortran = matches!(self.leaf(fortran), Some(Value::Bool(true) | Value::Int(1)));
                Obj::Array(Some(make_array(
                    self.shape(shape)?,
                    dtype,
                    self.raw_bytes(raw)?,
                    fortran,
                )?))
            }
            other => return Err(format!("BUILD on {}", obj_name(other))),
        };
        self.arena[target] = built;
        Ok(())
    }
}

/// Decodes Python's `raw-unicode-escape` (the UNICODE opcode of protocol 0): bytes are Latin-1
/// characters, except `\uXXXX` and `\UXXXXXXXX` after an odd number of backslashes.
fn raw_unicode_escape(bytes: &[u8]) -> Step<String> {
    let mut out = String::with_capacity(bytes.len());
    let mut i = 0;
    let mut backslashes = 0usize;
    while i < bytes.len() {
        let b = bytes[i];
        let digits = match b {
            b'u' if backslashes % 2 == 1 => 4,
            b'U' if backslashes % 2 == 1 => 8,
            _ => 0,
        };
        if digits == 0 {
            backslashes = if b == b'\\' { backslashes + 1 } else { 0 };
            out.push(char::from(b));
            i += 1;
            continue;
        }
        let hex = bytes
            .get(i + 1..i + 1 + digits)
            .and_then(|h| std::str::from_utf8(h).ok())
            .filter(|h| h.bytes().all(|c| c.is_ascii_hexdigit()))
            .ok_or("a \\u escape of a UNICODE argument is truncated or not hex")?;
        let code = u32::from_str_radix(hex, 16).map_err(|e| e.to_string())?;
        let c = char::from_u32(code)
            .ok_or_else(|| format!("\\u escape {code:#x} is not a Unicode character"))?;
        // The escape's backslash was pushed as a character: it belongs to the escape.
        out.pop();
        out.push(c);
        backslashes = 0;
        i += 1 + digits;
    }
    Ok(out)
}

fn obj_name(obj: &Obj) -> String {
    match obj {
        Obj::Leaf(v) => v.type_name(),
        Obj::List(_) => "list".into(),
        Obj::Tuple(_) => "tuple".into(),
        Obj::Dict(_) => "dict".into(),
        Obj::Global(k) => format!("{k:?}"),
        Obj::DType(_) => "numpy.dtype".into(),
        Obj::Array(_) => "numpy.ndarray".into(),
    }
}

fn pairs(flat: Vec<usize>) -> Step<Vec<(usize, usize)>> {
    if !flat.len().is_multiple_of(2) {
        return Err("odd number of items for a dict".into());
    }
    Ok(flat.chunks_exact(2).map(|c| (c[0], c[1])).collect())
}

fn element_count(shape: &[usize]) -> Step<usize> {
    shape
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| format!("array shape {shape:?} is too large"))
}

/// Builds an array from raw data: C or Fortran order in, row-major out.
fn make_array(shape: Vec<usize>, dtype: &DType, raw: &[u8], fortran: bool) -> Step<NdArray> {
    let count = element_count(&shape)?;
    let mut data = dtype.decode(raw, count)?;
    // Empty data needs no reordering (and its strides, with a 0 among huge dims, may overflow).
    if fortran && shape.len() > 1 && !data.is_empty() {
        data = fortran_to_c(&data, &shape);
    }
    Ok(NdArray {
        shape,
        dtype: dtype.name(),
        data,
    })
}

/// Reorders column-major data of `shape` into row-major order.
fn fortran_to_c(data: &[f64], shape: &[usize]) -> Vec<f64> {
    let n = shape.len();
    let mut c_strides = vec![1usize; n];
    for d in (0..n - 1).rev() {
        c_strides[d] = c_strides[d + 1] * shape[d + 1];
    }
    let mut out = vec![0.0; data.len()];
    let mut index = vec![0usize; n];
    for &x in data {
        let c: usize = index.iter().zip(&c_strides).map(|(i, s)| i * s).sum();
        out[c] = x;
        // Advance the Fortran index: the first axis varies fastest.
        for d in 0..n {
            index[d] += 1;
            if index[d] < shape[d] {
                break;
            }
            index[d] = 0;
        }
    }
    out
}

fn opcode_name(op: u8) -> &'static str {
    match op {
        b'P' | b'Q' => "persistent id",
        0x82..=0x84 => "extension registry",
        0x92 => "NEWOBJ_EX",
        b'i' | b'o' => "class instance",
        0x97 | 0x98 => "out-of-band buffer",
        _ => "unknown",
    }
}

/// Encodes a value as a protocol-3 pickle (`pickle.load` reads it back into the same Python
/// objects; arrays become float64 numpy arrays of the same shape).
pub fn to_bytes(value: &Value) -> Vec<u8> {
    let mut out = vec![0x80, 3];
    write_value(&mut out, value);
    out.push(b'.');
    out
}

/// Writes a pickle file atomically.
pub fn write_file(path: impl AsRef<Path>, value: &Value) -> Result<()> {
    crate::io::write_atomic(path, &to_bytes(value))
}

fn write_value(out: &mut Vec<u8>, value: &Value) {
    match value {
        Value::None => out.push(b'N'),
        Value::Bool(true) => out.push(0x88),
        Value::Bool(false) => out.push(0x89),
        Value::Int(i) => write_int(out, *i),
        Value::Float(x) => {
            out.push(b'G');
            out.extend_from_slice(&x.to_be_bytes());
        }
        Value::Str(s) => write_str(out, s),
        Value::Bytes(b) => {
            out.push(b'B');
            out.extend_from_slice(&(b.len() as u32).to_le_bytes());
            out.extend_from_slice(b);
        }
        Value::List(items) => {
            out.push(b']');
            if !items.is_empty() {
                out.push(b'(');
                items.iter().for_each(|v| write_value(out, v));
                out.push(b'e');
            }
        }
        Value::Tuple(items) => write_tuple(out, items.len(), |out| {
            items.iter().for_each(|v| write_value(out, v))
        }),
        Value::Dict(items) => {
            out.push(b'}');
            if !items.is_empty() {
                out.push(b'(');
                for (k, v) in items {
                    write_value(out, k);
                    write_value(out, v);
                }
                out.push(b'u');
            }
        }
        Value::Array(array) => write_array(out, array),
    }
}

fn write_int(out: &mut Vec<u8>, i: i64) {
    if let Ok(b) = u8::try_from(i) {
        out.extend_from_slice(&[b'K', b]);
    } else if let Ok(h) = u16::try_from(i) {
        out.push(b'M');
        out.extend_from_slice(&h.to_le_bytes());
    } else if let Ok(w) = i32::try_from(i) {
        out.push(b'J');
        out.extend_from_slice(&w.to_le_bytes());
    } else {
        out.extend_from_slice(&[0x8a, 8]);
        out.extend_from_slice(&i.to_le_bytes());
    }
}

fn write_str(out: &mut Vec<u8>, s: &str) {
    out.push(b'X');
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

/// A tuple of `n` items written by `items`: the short opcodes for 0-3 items, MARK ... TUPLE
/// beyond.
fn write_tuple(out: &mut Vec<u8>, n: usize, items: impl FnOnce(&mut Vec<u8>)) {
    match n {
        0 => out.push(b')'),
        1..=3 => {
            items(out);
            out.push(0x84 + n as u8);
        }
        _ => {
            out.push(b'(');
            items(out);
            out.push(b't');
        }
    }
}

/// An array as `ndarray.__reduce__` writes it:
/// `_reconstruct(ndarray, (0,), b'b')` then BUILD `(1, shape, dtype('<f8'), False, data)`.
fn write_array(out: &mut Vec<u8>, array: &NdArray) {
    out.extend_from_slice(b"cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\n");
    out.extend_from_slice(&[b'K', 0, 0x85, b'C', 1, b'b', 0x87, b'R']);
    out.push(b'(');
    write_int(out, 1);
    write_tuple(out, array.shape.len(), |out| {
        array.shape.iter().for_each(|&d| write_int(out, d as i64))
    });
    // dtype('f8', False, True) with state (3, '<', None, None, None, -1, -1, 0).
    out.extend_from_slice(b"cnumpy\ndtype\n");
    write_str(out, "f8");
    out.extend_from_slice(&[0x89, 0x88, 0x87, b'R', b'(']);
    write_int(out, 3);
    write_str(out, "<");
    out.extend_from_slice(b"NNN");
    write_int(out, -1);
    write_int(out, -1);
    write_int(out, 0);
    out.extend_from_slice(b"tb");
    out.push(0x89);
    let data: Vec<u8> = array.data.iter().flat_map(|x| x.to_le_bytes()).collect();
    write_value(out, &Value::Bytes(data));
    out.extend_from_slice(b"tb");
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `numpy.core.numeric._frombuffer(b'', dtype('<f8'), shape, order)` as protocol-2 opcodes,
    /// with the shape given as its (already encoded) dimension opcodes.
    fn frombuffer_with_shape(dims: &[u8], order: &str) -> Vec<u8> {
        let mut p = b"\x80\x02cnumpy.core.numeric\n_frombuffer\n(C\x00".to_vec();
        p.extend_from_slice(b"cnumpy\ndtype\nX\x03\x00\x00\x00<f8\x85R");
        p.push(b'(');
        p.extend_from_slice(dims);
        p.push(b't');
        p.extend_from_slice(b"X\x01\x00\x00\x00");
        p.extend_from_slice(order.as_bytes());
        p.extend_from_slice(b"tR.");
        p
    }

    /// A LONG1 opcode of 8 bytes.
    fn long8(v: u64) -> Vec<u8> {
        let mut b = vec![0x8a, 8];
        b.extend_from_slice(&v.to_le_bytes());
        b
    }

    #[test]
    fn shared_memo_objects_cannot_expand_exponentially() {
        // Each level is a list holding the previous level twice (through the memo): 40 levels
        // are 2^40 values from 290 bytes. The conversion used to run out of time and memory.
        let mut p = b"\x80\x02]q\x00".to_vec();
        for level in 0..40u8 {
            p.extend_from_slice(&[b'(', b'h', level, b'h', level, b'l', b'q', level + 1]);
        }
        p.push(b'.');
        let (_, msg) = from_bytes(&p).unwrap_err();
        assert!(msg.contains("expands"), "{msg}");
        // Sharing within the budget still reads.
        let mut p = b"\x80\x02]q\x00".to_vec();
        for level in 0..4u8 {
            p.extend_from_slice(&[b'(', b'h', level, b'h', level, b'l', b'q', level + 1]);
        }
        p.push(b'.');
        assert!(matches!(from_bytes(&p), Ok(Value::List(l)) if l.len() == 2));
    }

    #[test]
    fn item_count_times_item_size_overflow_is_an_error() {
        // 2^62 float64 items: `count * size` used to overflow.
        let p = frombuffer_with_shape(&long8(1 << 62), "C");
        let (_, msg) = from_bytes(&p).unwrap_err();
        assert!(msg.contains("array data holds 0 bytes"), "{msg}");
    }

    #[test]
    fn fortran_array_with_a_zero_and_huge_dimensions_is_empty() {
        // (0, 2^40, 2^40) in Fortran order: the C strides used to overflow.
        let mut dims = b"K\x00".to_vec();
        dims.extend(long8(1 << 40));
        dims.extend(long8(1 << 40));
        let p = frombuffer_with_shape(&dims, "F");
        let Value::Array(a) = from_bytes(&p).unwrap() else {
            panic!("not an array");
        };
        assert_eq!(a.shape, vec![0, 1 << 40, 1 << 40]);
        assert!(a.data.is_empty());
    }

    #[test]
    fn protocol_0_unicode_is_raw_unicode_escape() {
        // Python writes UNICODE as raw-unicode-escape: Latin-1 bytes and \uXXXX escapes (the
        // protocol-0 form of numpy array bytes); it used to be refused as "not UTF-8".
        let v = from_bytes(b"Vcaf\xe9 \\u20ac \\U0001f600 \\u005c\n.").unwrap();
        assert_eq!(v, Value::Str("caf\u{e9} \u{20ac} \u{1f600} \\".into()));
        assert!(from_bytes(b"V\\u12\n.").is_err());
        assert!(from_bytes(b"V\\ud800\n.").is_err());
    }
}
