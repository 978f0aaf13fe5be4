//! What the machine builds for calls, globals and persistent ids: tensor
//! rebuilds and storages understood, every other call kept as inert data.

use super::machine::{invalid, Machine, PResult};
use super::*;

impl Machine<'_> {
    pub(super) fn global(&mut self, module: &str, name: &str) -> PResult<()> {
        self.push_obj(Object::Global(Global::resolve(module, name)))
    }

    pub(super) fn int_of(&self, v: Value, what: &str) -> PResult<u64> {
        match v {
            Value::Int(i) if i >= 0 => Ok(i as u64),
            Value::Bool(b) => Ok(b as u64),
            _ => invalid(format!("{what} is not a non-negative integer")),
        }
    }

    pub(super) fn int_tuple(&self, v: Value, what: &str) -> PResult<Vec<u64>> {
        match self.obj(v) {
            Some(Object::Tuple(t)) | Some(Object::List(t)) => {
                if t.len() > self.limits.max_dims {
                    return Err(PickleErrorKind::LimitExceeded("tensor dimensions"));
                }
                t.iter().map(|&x| self.int_of(x, what)).collect()
            }
            _ => invalid(format!("{what} is not a tuple")),
        }
    }

    pub(super) fn tuple_args(&self, args: Value) -> PResult<Vec<Value>> {
        match self.obj(args) {
            Some(Object::Tuple(t)) => Ok(t.clone()),
            _ => invalid("call arguments are not a tuple"),
        }
    }

    pub(super) fn rebuild_tensor(&mut self, args: Value) -> PResult<Value> {
        let a = self.tuple_args(args)?;
        if a.len() < 4 {
            return invalid("_rebuild_tensor needs (storage, offset, size, stride)");
        }
        let storage = match self.obj(a[0]) {
            Some(Object::Storage(s)) => s.clone(),
            _ => return invalid("_rebuild_tensor: first argument is not a storage"),
        };
        let offset = self.int_of(a[1], "storage offset")?;
        let shape = self.int_tuple(a[2], "tensor size")?;
        let stride = self.int_tuple(a[3], "tensor stride")?;
        if shape.len() != stride.len() {
            return invalid(format!(
                "tensor size has {} dimensions, stride {}",
                shape.len(),
                stride.len()
            ));
        }
        self.alloc(Object::Tensor(TensorMeta {
            storage,
            offset,
            shape,
            stride,
        }))
    }

    /// `callable(*args)` for the callables understood; opaque otherwise.
    pub(super) fn call(&mut self, callable: Value, args: Value) -> PResult<Value> {
        let global = match self.obj(callable) {
            Some(Object::Global(g)) => g.clone(),
            Some(Object::Opaque(_)) => {
                return self.alloc(Object::Opaque(Opaque {
                    class: "<call>".into(),
                    args: Some(args),
                    state: None,
                }))
            }
            _ => return invalid("REDUCE on a value that is not a global"),
        };
        match global {
            Global::RebuildTensorV2 | Global::RebuildTensor => self.rebuild_tensor(args),
            Global::RebuildParameter => {
                let a = self.tuple_args(args)?;
                match a.first() {
                    Some(&t) if matches!(self.obj(t), Some(Object::Tensor(_))) => Ok(t),
                    _ => invalid("_rebuild_parameter: first argument is not a tensor"),
                }
            }
            Global::OrderedDict => {
                let a = self.tuple_args(args)?;
                let mut entries = Vec::new();
                if let Some(&init) = a.first() {
                    // OrderedDict([(k, v), ...]) or dict({...}).
                    match self.obj(init) {
                        Some(Object::List(l)) | Some(Object::Tuple(l)) => {
                            for &pair in l {
                                match self.obj(pair) {
                                    Some(Object::Tuple(kv)) if kv.len() == 2 => {
                                        entries.push((kv[0], kv[1]))
                                    }
                                    _ => return invalid("OrderedDict item is not a pair"),
                                }
                            }
                        }
                        Some(Object::Dict(d)) => entries.extend_from_slice(d),
                        _ => return invalid("OrderedDict argument is not a list of pairs"),
                    }
                }
                self.alloc(Object::Dict(entries))
            }
            Global::StorageClass(_) => invalid("storage classes are not called"),
            Global::Other(class) => self.alloc(Object::Opaque(Opaque {
                class,
                args: Some(args),
                state: None,
            })),
        }
    }

    pub(super) fn new_object(&mut self, cls: Value, args: Option<Value>) -> PResult<Value> {
        let class = match self.obj(cls) {
            Some(Object::Global(Global::Other(c))) => c.clone(),
            Some(Object::Global(Global::OrderedDict)) => {
                return self.alloc(Object::Dict(Vec::new()))
            }
            Some(Object::Global(_)) | Some(Object::Opaque(_)) => "<new>".to_string(),
            _ => return invalid("NEWOBJ on a value that is not a class"),
        };
        self.alloc(Object::Opaque(Opaque {
            class,
            args,
            state: None,
        }))
    }

    pub(super) fn persistent_load(&mut self, pid: Value) -> PResult<Value> {
        let fields = match self.obj(pid) {
            Some(Object::Tuple(t)) => t.clone(),
            _ => {
                return self.alloc(Object::Opaque(Opaque {
                    class: "<persistent id>".into(),
                    args: Some(pid),
                    state: None,
                }))
            }
        };
        let is_storage = fields
            .first()
            .and_then(|&v| match self.obj(v) {
                Some(Object::Str(s)) => Some(s == "storage"),
                _ => None,
            })
            .unwrap_or(false);
        if !is_storage {
            return self.alloc(Object::Opaque(Opaque {
                class: "<persistent id>".into(),
                args: Some(pid),
                state: None,
            }));
        }
        if fields.len() != 5 {
            return invalid(
                "storage persistent id is not (\"storage\", class, key, location, numel)",
            );
        }
        let elem = match self.obj(fields[1]) {
            Some(Object::Global(Global::StorageClass(t))) => *t,
            Some(Object::Global(Global::Other(c))) => {
                return invalid(format!("unsupported storage class {c}"))
            }
            _ => return invalid("storage persistent id: class is not a storage class"),
        };
        let key = match self.obj(fields[2]) {
            Some(Object::Str(s)) => s.clone(),
            _ => return invalid("storage persistent id: key is not a string"),
        };
        let numel = self.int_of(fields[4], "storage size")?;
        self.alloc(Object::Storage(StorageRef { elem, key, numel }))
    }

    pub(super) fn int_from_le(&mut self, bytes: &[u8]) -> PResult<()> {
        if bytes.is_empty() {
            return self.push(Value::Int(0));
        }
        if bytes.len() <= 8 {
            let neg = bytes[bytes.len() - 1] & 0x80 != 0;
            let mut a = [if neg { 0xff } else { 0 }; 8];
            a[..bytes.len()].copy_from_slice(bytes);
            return self.push(Value::Int(i64::from_le_bytes(a)));
        }
        self.push_obj(Object::BigInt(bytes.to_vec()))
    }

    pub(super) fn text_int(&mut self, line: &str) -> PResult<()> {
        let t = line.trim().trim_end_matches('L');
        match t {
            "01" => return self.push(Value::Bool(true)),
            "00" => return self.push(Value::Bool(false)),
            _ => {}
        }
        match t.parse::<i64>() {
            Ok(i) => self.push(Value::Int(i)),
            Err(_)
                if !t.is_empty()
                    && t.trim_start_matches('-')
                        .bytes()
                        .all(|b| b.is_ascii_digit()) =>
            {
                self.push_obj(Object::BigInt(Vec::new()))
            }
            Err(_) => invalid(format!("bad integer literal {t:?}")),
        }
    }
}
