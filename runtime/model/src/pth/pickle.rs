//! A pickle reader for the protocol-2 subset `torch.save` emits: a stack machine that builds
//! values and never executes anything.
//!
//! Three calls are understood: `torch._utils._rebuild_tensor_v2` (a tensor view of a storage),
//! `torch._utils._rebuild_parameter` (the same tensor) and `collections.OrderedDict` (a dict).
//! Every other call (optimizer classes, numpy scalars, `_codecs.encode`, …) becomes an opaque
//! [`Value::Object`] holding its arguments. Memo entries are copies, not shared references:
//! `torch.save` memoizes a dict before filling it and never reads it back, so only the value
//! on the stack matters. Every length is checked against the remaining bytes before anything
//! is allocated, copies out of the memo are charged to a budget proportional to the pickle's
//! size, and values may nest at most [`MAX_DEPTH`] levels, so a hostile pickle can neither
//! make the reader allocate without bound nor overflow its stack.

use std::collections::BTreeMap;

use super::PthError;

/// A value built by the pickle machine.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Bytes(Vec<u8>),
    Tuple(Vec<Value>),
    List(Vec<Value>),
    /// Insertion-ordered pairs (keys may be any value; checkpoints use strings and ints).
    Dict(Vec<(Value, Value)>),
    /// A `GLOBAL` reference, not yet called.
    Global {
        module: String,
        name: String,
    },
    /// A persistent id `('storage', torch.<Type>Storage, key, location, numel)`.
    Storage {
        class: String,
        key: String,
        numel: u64,
    },
    /// `_rebuild_tensor_v2(storage, offset, size, stride, …)`.
    Tensor(TensorRef),
    /// Any other call, kept as data and never executed.
    Object {
        module: String,
        name: String,
        args: Box<Value>,
    },
}

/// Where a tensor's elements live: a view (offset, sizes, strides, in elements) of a storage.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct TensorRef {
    /// Storage class name, e.g. `FloatStorage`.
    pub class: String,
    /// Storage key: the entry `data/<key>` of the archive.
    pub key: String,
    /// Elements in the storage, as the pickle declares.
    pub numel: u64,
    pub offset: u64,
    pub size: Vec<u64>,
    pub stride: Vec<u64>,
}

/// Deepest stack or mark nesting accepted.
const MAX_STACK: usize = 1 << 20;
/// Deepest value nesting accepted (checkpoints nest a handful of levels): keeps the recursive
/// clone, drop and size walk of a value shallow, whatever the pickle.
const MAX_DEPTH: u32 = 100;

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    /// Offset and byte of the opcode being executed, for errors.
    op_at: usize,
    op: u8,
    stack: Vec<Value>,
    /// Nesting depth of each stack value (0 for a scalar or an empty container).
    depths: Vec<u32>,
    marks: Vec<usize>,
    memo: BTreeMap<u32, (Value, u32)>,
    /// Remaining budget for copies out of the memo, in value nodes.
    copy_budget: usize,
}

/// Runs `data` to its `STOP` and returns the value left on the stack.
pub(crate) fn load(data: &[u8]) -> Result<Value, PthError> {
    let mut m = Machine {
        data,
        pos: 0,
        op_at: 0,
        op: 0,
        stack: Vec::new(),
        depths: Vec::new(),
        marks: Vec::new(),
        memo: BTreeMap::new(),
        copy_budget: data.len().saturating_mul(16).saturating_add(1 << 16),
    };
    m.run()
}

impl Machine<'_> {
    fn err(&self, problem: impl Into<String>) -> PthError {
        PthError::Pickle {
            offset: self.op_at,
            opcode: self.op,
            problem: problem.into(),
        }
    }

    fn take(&mut self, n: usize) -> Result<&[u8], PthError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.data.len())
            .ok_or_else(|| {
                self.err(format!(
                    "needs {n} bytes, {} remain (truncated or hostile length)",
                    self.data.len().saturating_sub(self.pos)
                ))
            })?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn byte(&mut self) -> Result<u8, PthError> {
        Ok(self.take(1)?[0])
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], PthError> {
        let s = self.take(N)?;
        let mut a = [0; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    fn u32_len(&mut self) -> Result<usize, PthError> {
        Ok(usize::try_from(u32::from_le_bytes(self.array()?)).unwrap_or(usize::MAX))
    }

    fn line(&mut self) -> Result<String, PthError> {
        let rest = &self.data[self.pos.min(self.data.len())..];
        let n = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| self.err("unterminated GLOBAL line"))?;
        let s = std::str::from_utf8(&rest[..n])
            .map_err(|_| self.err("GLOBAL name is not UTF-8"))?
            .to_owned();
        self.pos += n + 1;
        Ok(s)
    }

    fn string(&mut self, n: usize) -> Result<Value, PthError> {
        let bytes = self.take(n)?.to_vec();
        let s = String::from_utf8(bytes).map_err(|_| self.err("string is not UTF-8"))?;
        Ok(Value::Str(s))
    }

    /// Pushes a scalar or an empty container.
    fn push(&mut self, v: Value) -> Result<(), PthError> {
        self.push_nested(v, 0)
    }

    fn push_nested(&mut self, v: Value, depth: u32) -> Result<(), PthError> {
        if self.stack.len() >= MAX_STACK {
            return Err(self.err("stack too deep"));
        }
        self.check_depth(depth)?;
        self.stack.push(v);
        self.depths.push(depth);
        Ok(())
    }

    fn check_depth(&self, depth: u32) -> Result<(), PthError> {
        if depth > MAX_DEPTH {
            return Err(self.err(format!("values nested deeper than {MAX_DEPTH} levels")));
        }
        Ok(())
    }

    fn pop(&mut self) -> Result<Value, PthError> {
        Ok(self.pop_nested()?.0)
    }

    fn pop_nested(&mut self) -> Result<(Value, u32), PthError> {
        let v = self
            .stack
            .pop()
            .ok_or_else(|| self.err("stack underflow"))?;
        Ok((v, self.depths.pop().unwrap_or(0)))
    }

    /// The top value, after raising its depth to hold a child of depth `child`.
    fn top(&mut self, child: u32) -> Result<&mut Value, PthError> {
        let depth = self
            .depths
            .last()
            .copied()
            .ok_or_else(|| self.err("stack underflow"))?
            .max(child.saturating_add(1));
        self.check_depth(depth)?;
        if let Some(d) = self.depths.last_mut() {
            *d = depth;
        }
        let e = self.err("stack underflow");
        self.stack.last_mut().ok_or(e)
    }

    /// The top `n` values and their deepest depth.
    fn pop_n(&mut self, n: usize) -> (Vec<Value>, u32) {
        let at = self.stack.len().saturating_sub(n);
        let depth = self.depths.split_off(at).into_iter().max().unwrap_or(0);
        (self.stack.split_off(at), depth)
    }

    /// Everything above the last mark, which is removed, and its deepest depth.
    fn pop_mark(&mut self) -> Result<(Vec<Value>, u32), PthError> {
        let mark = self.marks.pop().ok_or_else(|| self.err("no MARK"))?;
        if mark > self.stack.len() {
            return Err(self.err("MARK above the stack"));
        }
        Ok(self.pop_n(self.stack.len() - mark))
    }

    fn put(&mut self, index: u32) -> Result<(), PthError> {
        let v = self
            .stack
            .last()
            .ok_or_else(|| self.err("stack underflow"))?;
        let v = v.clone();
        self.charge(&v)?;
        let depth = self.depths.last().copied().unwrap_or(0);
        self.memo.insert(index, (v, depth));
        Ok(())
    }

    fn get(&mut self, index: u32) -> Result<(), PthError> {
        let (v, depth) = self
            .memo
            .get(&index)
            .ok_or_else(|| self.err(format!("memo entry {index} was never stored")))?
            .clone();
        self.charge(&v)?;
        self.push_nested(v, depth)
    }

    /// Charges a copy of `v` to the budget.
    fn charge(&mut self, v: &Value) -> Result<(), PthError> {
        let cost = nodes(v);
        self.copy_budget = self
            .copy_budget
            .checked_sub(cost)
            .ok_or_else(|| self.err("memo copies exceed the size budget (hostile pickle?)"))?;
        Ok(())
    }

    fn run(&mut self) -> Result<Value, PthError> {
        loop {
            self.op_at = self.pos;
            self.op = 0;
            self.op = self.byte()?;
            match self.op {
                0x80 => {
                    let proto = self.byte()?;
                    if proto > 5 {
                        return Err(self.err(format!("unknown protocol {proto}")));
                    }
                }
                0x95 => {
                    self.take(8)?; // FRAME: a length hint only
                }
                b'.' => {
                    // Strict: a well-formed pickle ends with exactly its result on the stack.
                    let v = self.pop()?;
                    if !self.stack.is_empty() || !self.marks.is_empty() {
                        return Err(self.err(format!(
                            "STOP with {} values and {} MARKs left over",
                            self.stack.len(),
                            self.marks.len()
                        )));
                    }
                    return Ok(v);
                }
                b'}' => self.push(Value::Dict(Vec::new()))?,
                b']' => self.push(Value::List(Vec::new()))?,
                b')' => self.push(Value::Tuple(Vec::new()))?,
                b'N' => self.push(Value::None)?,
                0x88 => self.push(Value::Bool(true))?,
                0x89 => self.push(Value::Bool(false))?,
                b'(' => {
                    if self.marks.len() >= MAX_STACK {
                        return Err(self.err("marks nested too deep"));
                    }
                    self.marks.push(self.stack.len());
                }
                b'0' => {
                    self.pop()?;
                }
                b'X' => {
                    let n = self.u32_len()?;
                    let v = self.string(n)?;
                    self.push(v)?;
                }
                0x8c => {
                    let n = usize::from(self.byte()?);
                    let v = self.string(n)?;
                    self.push(v)?;
                }
                b'B' => {
                    let n = self.u32_len()?;
                    let v = Value::Bytes(self.take(n)?.to_vec());
                    self.push(v)?;
                }
                b'C' => {
                    let n = usize::from(self.byte()?);
                    let v = Value::Bytes(self.take(n)?.to_vec());
                    self.push(v)?;
                }
                b'q' => {
                    let i = self.byte()?;
                    self.put(u32::from(i))?;
                }
                b'r' => {
                    let i = u32::from_le_bytes(self.array()?);
                    self.put(i)?;
                }
                0x94 => {
                    let i = u32::try_from(self.memo.len()).map_err(|_| self.err("memo full"))?;
                    self.put(i)?;
                }
                b'h' => {
                    let i = self.byte()?;
                    self.get(u32::from(i))?;
                }
                b'j' => {
                    let i = u32::from_le_bytes(self.array()?);
                    self.get(i)?;
                }
                b'J' => {
                    let v = i32::from_le_bytes(self.array()?);
                    self.push(Value::Int(i64::from(v)))?;
                }
                b'K' => {
                    let v = self.byte()?;
                    self.push(Value::Int(i64::from(v)))?;
                }
                b'M' => {
                    let v = u16::from_le_bytes(self.array()?);
                    self.push(Value::Int(i64::from(v)))?;
                }
                0x8a => {
                    let n = usize::from(self.byte()?);
                    if n > 8 {
                        return Err(self.err(format!("LONG1 of {n} bytes does not fit in 64 bits")));
                    }
                    let bytes = self.take(n)?;
                    let mut buf = if bytes.last().is_some_and(|&b| b & 0x80 != 0) {
                        [0xff; 8]
                    } else {
                        [0; 8]
                    };
                    buf[..n].copy_from_slice(bytes);
                    self.push(Value::Int(i64::from_le_bytes(buf)))?;
                }
                b'G' => {
                    let v = f64::from_be_bytes(self.array()?);
                    self.push(Value::Float(v))?;
                }
                b't' => {
                    let (items, depth) = self.pop_mark()?;
                    self.push_nested(Value::Tuple(items), depth + 1)?;
                }
                0x85..=0x87 => {
                    let n = usize::from(self.op - 0x84);
                    if self.stack.len() < n {
                        return Err(self.err("stack underflow"));
                    }
                    let (items, depth) = self.pop_n(n);
                    self.push_nested(Value::Tuple(items), depth + 1)?;
                }
                b'l' => {
                    let (items, depth) = self.pop_mark()?;
                    self.push_nested(Value::List(items), depth + 1)?;
                }
                b'd' => {
                    let (items, depth) = self.pop_mark()?;
                    let pairs = self.pairs(items)?;
                    self.push_nested(Value::Dict(pairs), depth + 1)?;
                }
                b'a' => {
                    let (v, depth) = self.pop_nested()?;
                    self.append(vec![v], depth)?;
                }
                b'e' => {
                    let (items, depth) = self.pop_mark()?;
                    self.append(items, depth)?;
                }
                b's' => {
                    let (v, dv) = self.pop_nested()?;
                    let (k, dk) = self.pop_nested()?;
                    self.set_items(vec![(k, v)], dv.max(dk))?;
                }
                b'u' => {
                    let (items, depth) = self.pop_mark()?;
                    let pairs = self.pairs(items)?;
                    self.set_items(pairs, depth)?;
                }
                b'c' => {
                    let module = self.line()?;
                    let name = self.line()?;
                    self.push(Value::Global { module, name })?;
                }
                0x93 => {
                    let name = self.pop()?;
                    let module = self.pop()?;
                    match (module, name) {
                        (Value::Str(module), Value::Str(name)) => {
                            self.push(Value::Global { module, name })?;
                        }
                        _ => return Err(self.err("STACK_GLOBAL needs two strings")),
                    }
                }
                b'R' | 0x81 => {
                    let (args, depth) = self.pop_nested()?;
                    let callable = self.pop()?;
                    let v = self.call(callable, args)?;
                    self.push_nested(v, depth + 1)?;
                }
                b'b' => {
                    // BUILD sets an object's state: kept nowhere, since no value we read needs it
                    // (an OrderedDict's `_metadata`, a numpy dtype's flags).
                    self.pop()?;
                    self.top(0)?;
                }
                b'Q' => {
                    let pid = self.pop()?;
                    let v = self.persistent(pid)?;
                    self.push(v)?;
                }
                op => return Err(self.err(format!("unsupported opcode 0x{op:02x}"))),
            }
        }
    }

    fn pairs(&self, items: Vec<Value>) -> Result<Vec<(Value, Value)>, PthError> {
        if !items.len().is_multiple_of(2) {
            return Err(self.err("odd number of items for a dict"));
        }
        let mut it = items.into_iter();
        let mut out = Vec::new();
        while let (Some(k), Some(v)) = (it.next(), it.next()) {
            out.push((k, v));
        }
        Ok(out)
    }

    fn append(&mut self, items: Vec<Value>, depth: u32) -> Result<(), PthError> {
        match self.top(depth)? {
            Value::List(list) => {
                list.extend(items);
                Ok(())
            }
            // An opaque object's list-like contents: kept out of the way.
            Value::Object { .. } => Ok(()),
            _ => Err(self.err("APPEND to something that is not a list")),
        }
    }

    fn set_items(&mut self, pairs: Vec<(Value, Value)>, depth: u32) -> Result<(), PthError> {
        match self.top(depth)? {
            Value::Dict(dict) => {
                dict.extend(pairs);
                Ok(())
            }
            Value::Object { .. } => Ok(()),
            _ => Err(self.err("SETITEM on something that is not a dict")),
        }
    }

    fn call(&self, callable: Value, args: Value) -> Result<Value, PthError> {
        let Value::Global { module, name } = callable else {
            return Err(self.err("REDUCE of something that is not a GLOBAL"));
        };
        let Value::Tuple(items) = args else {
            return Err(self.err("REDUCE arguments are not a tuple"));
        };
        match (module.as_str(), name.as_str()) {
            ("collections", "OrderedDict") if items.is_empty() => Ok(Value::Dict(Vec::new())),
            ("torch._utils", "_rebuild_tensor_v2") => self.rebuild_tensor(items),
            ("torch._utils", "_rebuild_parameter") => match items.into_iter().next() {
                Some(t @ Value::Tensor(_)) => Ok(t),
                _ => Err(self.err("_rebuild_parameter of something that is not a tensor")),
            },
            _ => Ok(Value::Object {
                module,
                name,
                args: Box::new(Value::Tuple(items)),
            }),
        }
    }

    fn rebuild_tensor(&self, items: Vec<Value>) -> Result<Value, PthError> {
        let mut it = items.into_iter();
        let (Some(storage), Some(offset), Some(size), Some(stride)) =
            (it.next(), it.next(), it.next(), it.next())
        else {
            return Err(self.err("_rebuild_tensor_v2 needs storage, offset, size and stride"));
        };
        let Value::Storage { class, key, numel } = storage else {
            return Err(self.err("_rebuild_tensor_v2 of something that is not a storage"));
        };
        let offset = self.count(&offset, "storage offset")?;
        let size = self.counts(size, "size")?;
        let stride = self.counts(stride, "stride")?;
        if size.len() != stride.len() {
            return Err(self.err(format!(
                "size has {} dims but stride has {}",
                size.len(),
                stride.len()
            )));
        }
        Ok(Value::Tensor(TensorRef {
            class,
            key,
            numel,
            offset,
            size,
            stride,
        }))
    }

    fn count(&self, v: &Value, what: &str) -> Result<u64, PthError> {
        match v {
            Value::Int(i) => u64::try_from(*i).map_err(|_| self.err(format!("negative {what}"))),
            _ => Err(self.err(format!("{what} is not an integer"))),
        }
    }

    fn counts(&self, v: Value, what: &str) -> Result<Vec<u64>, PthError> {
        match v {
            Value::Tuple(items) => items.iter().map(|i| self.count(i, what)).collect(),
            _ => Err(self.err(format!("{what} is not a tuple"))),
        }
    }

    fn persistent(&self, pid: Value) -> Result<Value, PthError> {
        let bad = || self.err("persistent id is not ('storage', type, key, location, numel)");
        let Value::Tuple(items) = pid else {
            return Err(bad());
        };
        match items.as_slice() {
            [
                Value::Str(tag),
                Value::Global { module, name },
                Value::Str(key),
                Value::Str(_),
                numel,
            ] if tag == "storage" && module == "torch" => Ok(Value::Storage {
                class: name.clone(),
                key: key.clone(),
                numel: self.count(numel, "storage size")?,
            }),
            _ => Err(bad()),
        }
    }
}

/// Size of a value for the copy budget: one per node, plus one per 16 bytes of text.
fn nodes(v: &Value) -> usize {
    match v {
        Value::Str(s) => 1 + s.len() / 16,
        Value::Bytes(b) => 1 + b.len() / 16,
        Value::Tuple(items) | Value::List(items) => 1 + items.iter().map(nodes).sum::<usize>(),
        Value::Dict(pairs) => {
            1 + pairs
                .iter()
                .map(|(k, v)| nodes(k) + nodes(v))
                .sum::<usize>()
        }
        Value::Object { args, .. } => 1 + nodes(args),
        Value::Tensor(t) => 1 + t.size.len(),
        _ => 1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem(data: &[u8]) -> (usize, u8, String) {
        match load(data) {
            Err(PthError::Pickle {
                offset,
                opcode,
                problem,
            }) => (offset, opcode, problem),
            other => panic!("expected a pickle error, got {other:?}"),
        }
    }

    #[test]
    fn small_values_round_trip() {
        // {'a': (1, -2, None), 'b': [7]}
        let v = load(&[
            0x80, 2, b'}', 0x8c, 1, b'a', b'K', 1, 0x8a, 1, 0xfe, b'N', 0x87, b's', 0x8c, 1, b'b',
            b']', b'K', 7, b'a', b's', b'.',
        ])
        .unwrap();
        assert_eq!(
            v,
            Value::Dict(vec![
                (
                    Value::Str("a".into()),
                    Value::Tuple(vec![Value::Int(1), Value::Int(-2), Value::None])
                ),
                (Value::Str("b".into()), Value::List(vec![Value::Int(7)])),
            ])
        );
    }

    #[test]
    fn unknown_calls_stay_opaque() {
        let v = load(b"\x80\x02cos\nsystem\nX\x02\x00\x00\x00ls\x85R.").unwrap();
        assert_eq!(
            v,
            Value::Object {
                module: "os".into(),
                name: "system".into(),
                args: Box::new(Value::Tuple(vec![Value::Str("ls".into())])),
            }
        );
    }

    #[test]
    fn hostile_inputs_are_named() {
        let (offset, opcode, p) = problem(b"\x80\x02\xff.");
        assert_eq!((offset, opcode), (2, 0xff));
        assert!(p.contains("unsupported opcode"));
        let (_, opcode, p) = problem(b"\x80\x02X\xf0\xff\xff\xffabc.");
        assert_eq!(opcode, b'X');
        assert!(p.contains("remain"), "{p}");
        assert!(problem(b"\x80\x02t.").2.contains("MARK"));
        assert!(problem(b"\x80\x02a.").2.contains("underflow"));
        assert!(problem(b"\x80\x02h\x05.").2.contains("never stored"));
        assert!(problem(b"\x80\x02\x8a\x09").2.contains("64 bits"));
        assert!(problem(b"\x80\x02").2.contains("remain"));
        assert!(problem(b"\x80\x02(N.").2.contains("left over"));
        // A million nested one-tuples: refused long before any recursion could overflow.
        let mut deep = vec![0x80, 2, b'N'];
        deep.extend(std::iter::repeat_n(0x85, 1_000_000));
        deep.push(b'.');
        assert!(problem(&deep).2.contains("nested deeper"));
        let mut lists = vec![0x80, 2];
        lists.extend(std::iter::repeat_n(b']', 200));
        lists.extend(std::iter::repeat_n(b'a', 199));
        lists.push(b'.');
        assert!(problem(&lists).2.contains("nested deeper"));
        assert!(
            problem(b"\x80\x02K\x00K\x01K\x02s.")
                .2
                .contains("not a dict")
        );
    }

    #[test]
    fn memo_copy_bombs_hit_the_budget() {
        // L = [0]; repeat { L = (L, L) } — doubling per 6 bytes would be exponential.
        // Each round: push a copy, pair it with the top, memoize the pair.
        let mut q = vec![0x80, 2, b']', b'K', 0, b'a', b'q', 0];
        for _ in 0..64 {
            q.extend([b'h', 0, b'h', 0, 0x86, b'q', 0, b'0']);
        }
        q.push(b'.');
        assert!(problem(&q).2.contains("budget"));
    }
}
