//! openpi's wire format: msgpack maps whose numpy arrays travel as
//! `{__ndarray__: true, data: <raw bytes>, dtype: "<f4", shape: [...]}` (the marker keys as
//! msgpack *bin*, as `openpi_client.msgpack_numpy` packs them), and the two messages Tandem
//! exchanges: an [`Observation`] out, a [`Reply`] with its `actions` chunk back.

/// A msgpack value (rmpv's), as servers' metadata and messages are built and read.
pub use rmpv::Value;

use crate::PolicyError;
use crate::observation::Observation;

/// A numpy array as it travels: dtype string (`<f4`, `|u1`, ...), shape, raw bytes.
#[derive(Clone, Debug, PartialEq)]
pub struct NdArray {
    /// numpy's `dtype.str`.
    pub dtype: String,
    /// The shape.
    pub shape: Vec<usize>,
    /// The raw bytes, C order.
    pub data: Vec<u8>,
}

impl NdArray {
    /// A float32 array.
    pub fn f32(values: &[f32], shape: &[usize]) -> Self {
        Self {
            dtype: "<f4".into(),
            shape: shape.to_vec(),
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }

    /// A uint8 array (images).
    pub fn u8(values: Vec<u8>, shape: &[usize]) -> Self {
        Self {
            dtype: "|u1".into(),
            shape: shape.to_vec(),
            data: values,
        }
    }

    /// The array as msgpack, its keys in numpy's order (`__ndarray__`, `data`, `dtype`,
    /// `shape`), so the bytes are those `openpi_client` packs.
    pub fn to_value(&self) -> Value {
        Value::Map(vec![
            (Value::Binary(b"__ndarray__".to_vec()), Value::Boolean(true)),
            (
                Value::Binary(b"data".to_vec()),
                Value::Binary(self.data.clone()),
            ),
            (
                Value::Binary(b"dtype".to_vec()),
                Value::from(self.dtype.as_str()),
            ),
            (
                Value::Binary(b"shape".to_vec()),
                Value::Array(self.shape.iter().map(|&d| Value::from(d as u64)).collect()),
            ),
        ])
    }

    /// The array a msgpack value holds, if it is one (its marker keys as bin or as str).
    pub fn from_value(value: &Value) -> Result<Self, String> {
        let Value::Map(entries) = value else {
            return Err(format!("{} where an array was expected", kind(value)));
        };
        let get = |key: &str| {
            entries
                .iter()
                .find(|(k, _)| k.as_slice() == Some(key.as_bytes()))
                .map(|(_, v)| v)
        };
        if get("__ndarray__").and_then(Value::as_bool) != Some(true) {
            return Err("a map that is not a numpy array (no `__ndarray__`)".into());
        }
        let dtype = get("dtype")
            .and_then(|d| d.as_slice())
            .and_then(|d| std::str::from_utf8(d).ok())
            .ok_or("an array without a dtype")?
            .to_string();
        let data = get("data")
            .and_then(Value::as_slice)
            .ok_or("an array without data")?
            .to_vec();
        let shape = get("shape")
            .and_then(Value::as_array)
            .ok_or("an array without a shape")?
            .iter()
            .map(|d| {
                d.as_u64()
                    .map(|d| d as usize)
                    .ok_or("a shape that is not integers")
            })
            .collect::<Result<Vec<_>, _>>()?;
        let array = Self { dtype, shape, data };
        let expected = array.elements() * array.item_size()?;
        if array.data.len() != expected {
            return Err(format!(
                "an array of shape {:?} and dtype {} with {} bytes (it needs {expected})",
                array.shape,
                array.dtype,
                array.data.len()
            ));
        }
        Ok(array)
    }

    /// How many elements its shape holds.
    pub fn elements(&self) -> usize {
        self.shape.iter().product()
    }

    /// Bytes per element of its dtype (the dtypes a policy's reply may use).
    fn item_size(&self) -> Result<usize, String> {
        match self.dtype.as_str() {
            "<f4" | "=f4" | "f4" => Ok(4),
            "<f8" | "=f8" | "f8" => Ok(8),
            "|u1" | "u1" => Ok(1),
            other => Err(format!(
                "an array of dtype `{other}` (float32 or float64 expected)"
            )),
        }
    }

    /// Its values as float32 (float64 narrowed); other dtypes are refused.
    pub fn to_f32(&self) -> Result<Vec<f32>, String> {
        match self.item_size()? {
            4 => Ok(self
                .data
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect()),
            8 => Ok(self
                .data
                .chunks_exact(8)
                .map(|b| {
                    let bytes = [b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]];
                    f64::from_le_bytes(bytes) as f32
                })
                .collect()),
            _ => Err(format!(
                "an array of dtype `{}` (float32 or float64 expected)",
                self.dtype
            )),
        }
    }
}

/// What a msgpack value is, for messages.
fn kind(value: &Value) -> &'static str {
    match value {
        Value::Nil => "nil",
        Value::Boolean(_) => "a boolean",
        Value::Integer(_) => "an integer",
        Value::F32(_) | Value::F64(_) => "a number",
        Value::String(_) => "a string",
        Value::Binary(_) => "bytes",
        Value::Array(_) => "a list",
        Value::Map(_) => "a map",
        Value::Ext(..) => "an extension value",
    }
}

/// msgpack bytes of `value`.
pub fn pack(value: &Value) -> Vec<u8> {
    let mut bytes = Vec::new();
    // Writing to a Vec cannot fail.
    let _ = rmpv::encode::write_value(&mut bytes, value);
    bytes
}

/// The msgpack value in `bytes`.
pub fn unpack(bytes: &[u8]) -> Result<Value, String> {
    let mut reader = bytes;
    let value = rmpv::decode::read_value(&mut reader).map_err(|e| format!("not msgpack: {e}"))?;
    if !reader.is_empty() {
        return Err(format!("{} bytes after the message", reader.len()));
    }
    Ok(value)
}

/// An observation as openpi's servers read it: `observation/state`, `observation/objects`,
/// one `observation/<camera>` per image, `prompt`; with a history, each array has a leading
/// time axis, oldest first.
pub fn observation_value(observation: &Observation) -> Value {
    let mut entries = Vec::new();
    let k = observation.frames.len();
    let stack = |shape: &[usize]| -> Vec<usize> {
        if observation.history > 1 {
            std::iter::once(k).chain(shape.iter().copied()).collect()
        } else {
            shape.to_vec()
        }
    };
    let state: Vec<f32> = observation
        .frames
        .iter()
        .flat_map(|f| f.state.iter().copied())
        .collect();
    let width = observation.frames.first().map_or(0, |f| f.state.len());
    entries.push((
        Value::from("observation/state"),
        NdArray::f32(&state, &stack(&[width])).to_value(),
    ));
    let objects: Vec<f32> = observation
        .frames
        .iter()
        .flat_map(|f| f.objects.iter().copied())
        .collect();
    let width = observation.frames.first().map_or(0, |f| f.objects.len());
    entries.push((
        Value::from("observation/objects"),
        NdArray::f32(&objects, &stack(&[width])).to_value(),
    ));
    for (i, camera) in observation.cameras.iter().enumerate() {
        let Some(first) = observation.frames.first().and_then(|f| f.images.get(i)) else {
            continue;
        };
        let pixels: Vec<u8> = observation
            .frames
            .iter()
            .filter_map(|f| f.images.get(i))
            .flat_map(|image| image.pixels.iter().copied())
            .collect();
        let shape = stack(&[first.height, first.width, 3]);
        entries.push((
            Value::from(format!("observation/{camera}")),
            NdArray::u8(pixels, &shape).to_value(),
        ));
    }
    entries.push((
        Value::from("prompt"),
        Value::from(observation.prompt.as_str()),
    ));
    Value::Map(entries)
}

/// The observation a request holds (its state and objects; images are not read back), for
/// a server Tandem runs itself. With a history (`[k, S]`), the frames one by one.
pub fn observation_of(value: &Value) -> Result<Observation, String> {
    let Value::Map(entries) = value else {
        return Err(format!("the observation is {}, not a map", kind(value)));
    };
    let get = |key: &str| {
        entries
            .iter()
            .find(|(k, _)| k.as_str() == Some(key))
            .map(|(_, v)| v)
    };
    let array = |key: &str| -> Result<(Vec<usize>, Vec<f32>), String> {
        let value = get(key).ok_or_else(|| format!("the observation has no `{key}`"))?;
        let array = NdArray::from_value(value).map_err(|e| format!("`{key}` is {e}"))?;
        Ok((array.shape.clone(), array.to_f32()?))
    };
    let (shape, state) = array("observation/state")?;
    let objects = match get("observation/objects") {
        Some(_) => array("observation/objects")?.1,
        None => Vec::new(),
    };
    let frames = if shape.len() == 2 { shape[0].max(1) } else { 1 };
    let split = |values: &[f32]| -> Vec<Vec<f32>> {
        let width = values.len() / frames;
        (0..frames)
            .map(|i| values[i * width..(i + 1) * width].to_vec())
            .collect()
    };
    let frames_of = split(&state)
        .into_iter()
        .zip(split(&objects))
        .map(|(state, objects)| crate::observation::Frame {
            state,
            objects,
            images: Vec::new(),
        })
        .collect();
    Ok(Observation {
        step: 0,
        frames: frames_of,
        history: frames,
        cameras: Vec::new(),
        prompt: get("prompt")
            .and_then(Value::as_str)
            .unwrap_or_default()
            .to_string(),
    })
}

/// A server's answer to one observation: its chunk of actions (`[H, width]`, as sent) and
/// how long it says inference took.
#[derive(Clone, Debug, PartialEq)]
pub struct Reply {
    /// The actions, row-major.
    pub actions: Vec<f32>,
    /// Rows (the chunk's length H).
    pub rows: usize,
    /// Entries per row.
    pub width: usize,
    /// `server_timing.infer_ms`, when the server says.
    pub infer_ms: Option<f64>,
}

/// The reply a server's message holds: a map with `actions`, a float array of one or two
/// dimensions (`[width]` is a chunk of one); anything else is refused with the reason.
pub fn reply(value: &Value) -> Result<Reply, PolicyError> {
    let malformed = |why: String| PolicyError::Malformed(why);
    let Value::Map(entries) = value else {
        return Err(malformed(format!(
            "the reply is {}, not a map",
            kind(value)
        )));
    };
    let get = |key: &str| {
        entries
            .iter()
            .find(|(k, _)| k.as_slice() == Some(key.as_bytes()))
            .map(|(_, v)| v)
    };
    let actions = get("actions").ok_or_else(|| malformed("the reply has no `actions`".into()))?;
    let array = NdArray::from_value(actions).map_err(|e| malformed(format!("`actions` is {e}")))?;
    let (rows, width) = match array.shape.as_slice() {
        [width] => (1, *width),
        [rows, width] => (*rows, *width),
        // A batch of one, as some servers send it.
        [1, rows, width] => (*rows, *width),
        other => {
            return Err(malformed(format!(
                "`actions` has shape {other:?}; [H, width] or [width] is expected"
            )));
        }
    };
    if rows == 0 {
        return Err(malformed("`actions` is an empty chunk".into()));
    }
    let actions = array
        .to_f32()
        .map_err(|e| malformed(format!("`actions` is {e}")))?;
    let infer_ms = get("server_timing").and_then(Value::as_map).and_then(|t| {
        t.iter()
            .find(|(k, _)| k.as_str() == Some("infer_ms"))
            .and_then(|(_, v)| v.as_f64())
    });
    Ok(Reply {
        actions,
        rows,
        width,
        infer_ms,
    })
}

/// A reply's msgpack value (for the servers Tandem runs itself).
pub fn reply_value(actions: &[f32], rows: usize, width: usize, infer_ms: f64) -> Value {
    Value::Map(vec![
        (
            Value::from("actions"),
            NdArray::f32(actions, &[rows, width]).to_value(),
        ),
        (
            Value::from("server_timing"),
            Value::Map(vec![(Value::from("infer_ms"), Value::from(infer_ms))]),
        ),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(bytes: &[u8]) -> String {
        bytes.iter().map(|b| format!("{b:02x}")).collect()
    }

    fn unhex(text: &str) -> Vec<u8> {
        (0..text.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&text[i..i + 2], 16).expect("hex"))
            .collect()
    }

    #[test]
    fn an_array_packs_to_the_bytes_openpi_client_packs() {
        // `msgpack_numpy.Packer().pack({"observation/state": np.array([1.0, 2.0],
        // np.float32), "prompt": "x"})`, from openpi-client 0.1.2.
        let value = Value::Map(vec![
            (
                Value::from("observation/state"),
                NdArray::f32(&[1.0, 2.0], &[2]).to_value(),
            ),
            (Value::from("prompt"), Value::from("x")),
        ]);
        assert_eq!(
            hex(&pack(&value)),
            "82b16f62736572766174696f6e2f737461746584c40b5f5f6e6461727261795f5fc3c40464617461c4080000803f00000040c4056474797065a33c6634c40573686170659102a670726f6d7074a178"
        );
    }

    #[test]
    fn a_reply_packed_by_openpi_client_is_read() {
        // `{"actions": np.zeros((1, 2), np.float32), "server_timing": {"infer_ms": 0.1}}`.
        let bytes = unhex(
            "82a7616374696f6e7384c40b5f5f6e6461727261795f5fc3c40464617461c4080000000000000000c4056474797065a33c6634c4057368617065920102ad7365727665725f74696d696e6781a8696e6665725f6d73cb3fb999999999999a",
        );
        let reply = reply(&unpack(&bytes).expect("msgpack")).expect("a reply");
        assert_eq!((reply.rows, reply.width), (1, 2));
        assert_eq!(reply.actions, vec![0.0, 0.0]);
        assert_eq!(reply.infer_ms, Some(0.1));
    }

    #[test]
    fn malformed_replies_are_refused_with_the_reason() {
        let refused = |value: Value| match reply(&value) {
            Err(PolicyError::Malformed(why)) => why,
            other => panic!("accepted: {other:?}"),
        };
        assert!(refused(Value::from("boom")).contains("a string"));
        assert!(refused(Value::Map(vec![])).contains("no `actions`"));
        let three_d = NdArray::f32(&[0.0; 8], &[2, 2, 2]).to_value();
        assert!(refused(Value::Map(vec![(Value::from("actions"), three_d)])).contains("shape"));
        let ints = NdArray {
            dtype: "<i8".into(),
            shape: vec![1],
            data: vec![0; 8],
        }
        .to_value();
        assert!(refused(Value::Map(vec![(Value::from("actions"), ints)])).contains("<i8"));
        let short = NdArray {
            dtype: "<f4".into(),
            shape: vec![3],
            data: vec![0; 8],
        }
        .to_value();
        assert!(refused(Value::Map(vec![(Value::from("actions"), short)])).contains("bytes"));
    }

    #[test]
    fn a_reply_round_trips() {
        let value = reply_value(&[1.0, 2.0, 3.0, 4.0], 2, 2, 1.5);
        let back = reply(&unpack(&pack(&value)).expect("msgpack")).expect("reply");
        assert_eq!(back.actions, vec![1.0, 2.0, 3.0, 4.0]);
        assert_eq!((back.rows, back.width, back.infer_ms), (2, 2, Some(1.5)));
    }
}
