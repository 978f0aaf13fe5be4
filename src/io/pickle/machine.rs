//! The pickle virtual machine: one opcode at a time over an explicit stack.

use std::collections::HashMap;

use super::*;

pub(super) type PResult<T> = std::result::Result<T, PickleErrorKind>;

pub(super) struct Machine<'a> {
    pub(super) data: &'a [u8],
    pub(super) pos: usize,
    pub(super) limits: Limits,
    pub(super) stack: Vec<Value>,
    pub(super) marks: Vec<usize>,
    pub(super) memo: HashMap<u64, Value>,
    pub(super) objects: Vec<Object>,
    pub(super) items: usize,
}

/// Unpickles `data` under `limits`. Nothing in the pickle is executed.
pub fn unpickle(data: &[u8], limits: &Limits) -> Result<Unpickled, PickleError> {
    if data.len() > limits.max_input {
        return Err(PickleError {
            offset: 0,
            kind: PickleErrorKind::LimitExceeded("pickle size"),
        });
    }
    let mut m = Machine {
        data,
        pos: 0,
        limits: *limits,
        stack: Vec::new(),
        marks: Vec::new(),
        memo: HashMap::new(),
        objects: Vec::new(),
        items: 0,
    };
    loop {
        let at = m.pos;
        match m.step() {
            Ok(Some(root)) => {
                return Ok(Unpickled {
                    objects: m.objects,
                    root,
                })
            }
            Ok(None) => {}
            Err(kind) => return Err(PickleError { offset: at, kind }),
        }
    }
}

pub(super) fn invalid<T>(msg: impl Into<String>) -> PResult<T> {
    Err(PickleErrorKind::Invalid(msg.into()))
}

impl<'a> Machine<'a> {
    pub(super) fn take(&mut self, n: usize) -> PResult<&'a [u8]> {
        let end = self
            .pos
            .checked_add(n)
            .ok_or(PickleErrorKind::UnexpectedEof)?;
        let s = self
            .data
            .get(self.pos..end)
            .ok_or(PickleErrorKind::UnexpectedEof)?;
        self.pos = end;
        Ok(s)
    }

    pub(super) fn u8(&mut self) -> PResult<u8> {
        Ok(self.take(1)?[0])
    }

    pub(super) fn u16(&mut self) -> PResult<u16> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    pub(super) fn u32(&mut self) -> PResult<u32> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    pub(super) fn u64(&mut self) -> PResult<u64> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }

    /// Length of a sized argument, which must fit in what is left.
    pub(super) fn len_u64(&mut self, n: u64) -> PResult<usize> {
        let left = (self.data.len() - self.pos) as u64;
        if n > left {
            return Err(PickleErrorKind::UnexpectedEof);
        }
        Ok(n as usize)
    }

    pub(super) fn line(&mut self) -> PResult<&'a [u8]> {
        let rest = &self.data[self.pos..];
        let nl = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or(PickleErrorKind::UnexpectedEof)?;
        self.pos += nl + 1;
        Ok(&rest[..nl])
    }

    pub(super) fn line_str(&mut self) -> PResult<&'a str> {
        let l = self.line()?;
        std::str::from_utf8(l).or_else(|_| invalid("text argument is not UTF-8"))
    }

    pub(super) fn push(&mut self, v: Value) -> PResult<()> {
        if self.stack.len() >= self.limits.max_stack {
            return Err(PickleErrorKind::LimitExceeded("stack depth"));
        }
        self.stack.push(v);
        Ok(())
    }

    pub(super) fn pop(&mut self) -> PResult<Value> {
        let floor = self.marks.last().copied().unwrap_or(0);
        if self.stack.len() <= floor {
            return Err(PickleErrorKind::StackUnderflow);
        }
        self.stack.pop().ok_or(PickleErrorKind::StackUnderflow)
    }

    pub(super) fn top(&mut self) -> PResult<Value> {
        let floor = self.marks.last().copied().unwrap_or(0);
        if self.stack.len() <= floor {
            return Err(PickleErrorKind::StackUnderflow);
        }
        self.stack
            .last()
            .copied()
            .ok_or(PickleErrorKind::StackUnderflow)
    }

    pub(super) fn pop_mark(&mut self) -> PResult<Vec<Value>> {
        let mark = self.marks.pop().ok_or(PickleErrorKind::NoMark)?;
        Ok(self.stack.split_off(mark))
    }

    pub(super) fn count_items(&mut self, n: usize) -> PResult<()> {
        self.items = self.items.saturating_add(n);
        if self.items > self.limits.max_items {
            return Err(PickleErrorKind::LimitExceeded("container items"));
        }
        Ok(())
    }

    pub(super) fn alloc(&mut self, o: Object) -> PResult<Value> {
        if self.objects.len() >= self.limits.max_objects || self.objects.len() >= u32::MAX as usize
        {
            return Err(PickleErrorKind::LimitExceeded("objects"));
        }
        let n = match &o {
            Object::Tuple(v) | Object::List(v) | Object::Set(v) => v.len(),
            Object::Dict(d) => d.len() * 2,
            _ => 0,
        };
        self.count_items(n)?;
        self.objects.push(o);
        Ok(Value::Obj(ObjId((self.objects.len() - 1) as u32)))
    }

    pub(super) fn push_obj(&mut self, o: Object) -> PResult<()> {
        let v = self.alloc(o)?;
        self.push(v)
    }

    pub(super) fn obj(&self, v: Value) -> Option<&Object> {
        match v {
            Value::Obj(id) => self.objects.get(id.0 as usize),
            _ => None,
        }
    }

    pub(super) fn obj_mut(&mut self, v: Value) -> Option<&mut Object> {
        match v {
            Value::Obj(id) => self.objects.get_mut(id.0 as usize),
            _ => None,
        }
    }

    pub(super) fn put(&mut self, key: u64) -> PResult<()> {
        let v = self.top()?;
        if !self.memo.contains_key(&key) && self.memo.len() >= self.limits.max_memo {
            return Err(PickleErrorKind::LimitExceeded("memo entries"));
        }
        self.memo.insert(key, v);
        Ok(())
    }

    pub(super) fn get(&mut self, key: u64) -> PResult<()> {
        let v = *self
            .memo
            .get(&key)
            .ok_or(PickleErrorKind::MemoMissing(key))?;
        self.push(v)
    }

    pub(super) fn str_obj(&mut self, bytes: &[u8]) -> PResult<()> {
        let s = std::str::from_utf8(bytes).or_else(|_| invalid("string is not UTF-8"))?;
        self.push_obj(Object::Str(s.to_owned()))
    }

    /// Appends `vals` to the list / set (or drops them for an opaque object).
    pub(super) fn extend(&mut self, target: Value, vals: Vec<Value>) -> PResult<()> {
        self.count_items(vals.len())?;
        match self.obj_mut(target) {
            Some(Object::List(l)) | Some(Object::Set(l)) => {
                l.extend(vals);
                Ok(())
            }
            Some(Object::Opaque(_)) => Ok(()),
            _ => invalid("APPEND / ADDITEMS on a value that is not a list or set"),
        }
    }

    pub(super) fn set_items(&mut self, target: Value, vals: Vec<Value>) -> PResult<()> {
        if !vals.len().is_multiple_of(2) {
            return invalid("SETITEMS with an odd number of values");
        }
        self.count_items(vals.len())?;
        match self.obj_mut(target) {
            Some(Object::Dict(d)) => {
                d.extend(vals.chunks_exact(2).map(|kv| (kv[0], kv[1])));
                Ok(())
            }
            Some(Object::Opaque(_)) => Ok(()),
            _ => invalid("SETITEM on a value that is not a dict"),
        }
    }

    /// One opcode; `Some(root)` at `STOP`.
    fn step(&mut self) -> PResult<Option<Value>> {
        let op = self.u8()?;
        match op {
            // --- framing and protocol
            0x80 => {
                let p = self.u8()?;
                if p > 5 {
                    return Err(PickleErrorKind::UnsupportedProtocol(p));
                }
            }
            0x95 => {
                // FRAME: a length hint only; must fit in the input.
                let n = self.u64()?;
                self.len_u64(n)?;
            }
            b'.' => {
                let v = self.pop()?;
                return Ok(Some(v));
            }
            // --- stack manipulation
            b'(' => {
                if self.marks.len() >= self.limits.max_marks {
                    return Err(PickleErrorKind::LimitExceeded("nesting depth (marks)"));
                }
                self.marks.push(self.stack.len());
            }
            b'0' => {
                self.pop()?;
            }
            b'1' => {
                self.pop_mark()?;
            }
            b'2' => {
                let v = self.top()?;
                self.push(v)?;
            }
            // --- constants
            b'N' => self.push(Value::None)?,
            0x88 => self.push(Value::Bool(true))?,
            0x89 => self.push(Value::Bool(false))?,
            // --- integers
            b'J' => {
                let v = self.u32()? as i32;
                self.push(Value::Int(v as i64))?;
            }
            b'K' => {
                let v = self.u8()?;
                self.push(Value::Int(v as i64))?;
            }
            b'M' => {
                let v = self.u16()?;
                self.push(Value::Int(v as i64))?;
            }
            b'I' | b'L' => {
                let l = self.line_str()?;
                self.text_int(l)?;
            }
            0x8a => {
                let n = self.u8()? as u64;
                let n = self.len_u64(n)?;
                let b = self.take(n)?;
                self.int_from_le(b)?;
            }
            0x8b => {
                let n = self.u32()? as i32;
                if n < 0 {
                    return invalid("LONG4 with a negative length");
                }
                let n = self.len_u64(n as u64)?;
                let b = self.take(n)?;
                self.int_from_le(b)?;
            }
            // --- floats
            b'F' => {
                let l = self.line_str()?;
                let f = l
                    .trim()
                    .parse::<f64>()
                    .or_else(|_| invalid(format!("bad float literal {l:?}")))?;
                self.push(Value::Float(f))?;
            }
            b'G' => {
                let b = self.take(8)?;
                let mut a = [0u8; 8];
                a.copy_from_slice(b);
                self.push(Value::Float(f64::from_be_bytes(a)))?;
            }
            // --- strings and bytes
            b'X' => {
                let n = self.u32()? as u64;
                let n = self.len_u64(n)?;
                let b = self.take(n)?;
                self.str_obj(b)?;
            }
            0x8c => {
                let n = self.u8()? as u64;
                let n = self.len_u64(n)?;
                let b = self.take(n)?;
                self.str_obj(b)?;
            }
            0x8d => {
                let n = self.u64()?;
                let n = self.len_u64(n)?;
                let b = self.take(n)?;
                self.str_obj(b)?;
            }
            b'V' => {
                // Raw-unicode-escape text; kept as written.
                let l = self.line()?;
                self.push_obj(Object::Str(String::from_utf8_lossy(l).into_owned()))?;
            }
            b'S' => {
                let l = self.line()?;
                let inner = match l {
                    [q, mid @ .., q2] if (*q == b'\'' || *q == b'"') && q == q2 => mid,
                    _ => return invalid("STRING argument is not quoted"),
                };
                self.push_obj(Object::Str(inner.iter().map(|&b| b as char).collect()))?;
            }
            b'T' | b'U' => {
                // BINSTRING / SHORT_BINSTRING: Python 2 str, read as Latin-1.
                let n = if op == b'T' {
                    let n = self.u32()? as i32;
                    if n < 0 {
                        return invalid("BINSTRING with a negative length");
                    }
                    n as u64
                } else {
                    self.u8()? as u64
                };
                let n = self.len_u64(n)?;
                let b = self.take(n)?;
                self.push_obj(Object::Str(b.iter().map(|&b| b as char).collect()))?;
            }
            b'B' | b'C' | 0x8e | 0x96 => {
                let n = match op {
                    b'B' => self.u32()? as u64,
                    b'C' => self.u8()? as u64,
                    _ => self.u64()?,
                };
                let n = self.len_u64(n)?;
                let b = self.take(n)?;
                self.push_obj(Object::Bytes(b.to_vec()))?;
            }
            // --- tuples, lists, dicts, sets
            b')' => self.push_obj(Object::Tuple(Vec::new()))?,
            b't' => {
                let items = self.pop_mark()?;
                self.push_obj(Object::Tuple(items))?;
            }
            0x85..=0x87 => {
                let n = (op - 0x84) as usize;
                let mut items = Vec::with_capacity(n);
                for _ in 0..n {
                    items.push(self.pop()?);
                }
                items.reverse();
                self.push_obj(Object::Tuple(items))?;
            }
            b']' => self.push_obj(Object::List(Vec::new()))?,
            b'l' => {
                let items = self.pop_mark()?;
                self.push_obj(Object::List(items))?;
            }
            b'a' => {
                let v = self.pop()?;
                let target = self.top()?;
                self.extend(target, vec![v])?;
            }
            b'e' => {
                let items = self.pop_mark()?;
                let target = self.top()?;
                self.extend(target, items)?;
            }
            b'}' => self.push_obj(Object::Dict(Vec::new()))?,
            b'd' => {
                let items = self.pop_mark()?;
                if items.len() % 2 != 0 {
                    return invalid("DICT with an odd number of values");
                }
                let d = items.chunks_exact(2).map(|kv| (kv[0], kv[1])).collect();
                self.push_obj(Object::Dict(d))?;
            }
            b's' => {
                let v = self.pop()?;
                let k = self.pop()?;
                let target = self.top()?;
                self.set_items(target, vec![k, v])?;
            }
            b'u' => {
                let items = self.pop_mark()?;
                let target = self.top()?;
                self.set_items(target, items)?;
            }
            0x8f => self.push_obj(Object::Set(Vec::new()))?,
            0x90 => {
                let items = self.pop_mark()?;
                let target = self.top()?;
                self.extend(target, items)?;
            }
            0x91 => {
                let items = self.pop_mark()?;
                self.push_obj(Object::Set(items))?;
            }
            // --- memo
            b'g' => {
                let l = self.line_str()?;
                let k = l
                    .trim()
                    .parse::<u64>()
                    .or_else(|_| invalid("bad GET key"))?;
                self.get(k)?;
            }
            b'h' => {
                let k = self.u8()? as u64;
                self.get(k)?;
            }
            b'j' => {
                let k = self.u32()? as u64;
                self.get(k)?;
            }
            b'p' => {
                let l = self.line_str()?;
                let k = l
                    .trim()
                    .parse::<u64>()
                    .or_else(|_| invalid("bad PUT key"))?;
                self.put(k)?;
            }
            b'q' => {
                let k = self.u8()? as u64;
                self.put(k)?;
            }
            b'r' => {
                let k = self.u32()? as u64;
                self.put(k)?;
            }
            0x94 => {
                let k = self.memo.len() as u64;
                self.put(k)?;
            }
            // --- globals and calls (never executed)
            b'c' => {
                let module = self.line_str()?;
                let name = self.line_str()?;
                self.global(module, name)?;
            }
            0x93 => {
                let name = self.pop()?;
                let module = self.pop()?;
                let (Some(Object::Str(m)), Some(Object::Str(n))) =
                    (self.obj(module), self.obj(name))
                else {
                    return invalid("STACK_GLOBAL operands are not strings");
                };
                let (m, n) = (m.clone(), n.clone());
                self.global(&m, &n)?;
            }
            b'R' => {
                let args = self.pop()?;
                let callable = self.pop()?;
                let v = self.call(callable, args)?;
                self.push(v)?;
            }
            0x81 => {
                let args = self.pop()?;
                let cls = self.pop()?;
                let v = self.new_object(cls, Some(args))?;
                self.push(v)?;
            }
            0x92 => {
                let _kwargs = self.pop()?;
                let args = self.pop()?;
                let cls = self.pop()?;
                let v = self.new_object(cls, Some(args))?;
                self.push(v)?;
            }
            b'i' => {
                let module = self.line_str()?;
                let name = self.line_str()?;
                let args = self.pop_mark()?;
                let args = self.alloc(Object::Tuple(args))?;
                let v = self.alloc(Object::Opaque(Opaque {
                    class: format!("{module}.{name}"),
                    args: Some(args),
                    state: None,
                }))?;
                self.push(v)?;
            }
            b'o' => {
                let mut items = self.pop_mark()?;
                if items.is_empty() {
                    return Err(PickleErrorKind::StackUnderflow);
                }
                let cls = items.remove(0);
                let args = self.alloc(Object::Tuple(items))?;
                let v = self.new_object(cls, Some(args))?;
                self.push(v)?;
            }
            b'b' => {
                let state = self.pop()?;
                let target = self.top()?;
                match self.obj_mut(target) {
                    Some(Object::Opaque(o)) => o.state = Some(state),
                    // OrderedDict `_metadata`, tensor hooks: not needed.
                    Some(Object::Dict(_)) | Some(Object::Tensor(_)) | Some(Object::List(_)) => {}
                    _ => return invalid("BUILD on a value that takes no state"),
                }
            }
            // --- persistent ids
            b'Q' => {
                let pid = self.pop()?;
                let v = self.persistent_load(pid)?;
                self.push(v)?;
            }
            b'P' => {
                let l = self.line()?;
                let pid = self.alloc(Object::Str(String::from_utf8_lossy(l).into_owned()))?;
                let v = self.persistent_load(pid)?;
                self.push(v)?;
            }
            // --- refused
            0x82..=0x84 => {
                return Err(PickleErrorKind::UnsupportedOpcode(
                    "EXT (extension registry)",
                ))
            }
            0x97 => return Err(PickleErrorKind::UnsupportedOpcode("NEXT_BUFFER")),
            0x98 => return Err(PickleErrorKind::UnsupportedOpcode("READONLY_BUFFER")),
            other => return Err(PickleErrorKind::UnknownOpcode(other)),
        }
        Ok(None)
    }
}
