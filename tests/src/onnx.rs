//! Small ONNX models written by hand (the protobuf messages of `onnx.proto` that a
//! feed-forward graph needs), so the tests of ONNX policies and monitors need no Python:
//! `features` float32 `[1, n]` → MatMul → Add → the named output `[1, m]`.

use std::path::Path;

use prost::Message;

/// `onnx.ModelProto`, the fields a graph needs.
#[derive(Clone, PartialEq, Message)]
struct ModelProto {
    #[prost(int64, tag = "1")]
    ir_version: i64,
    #[prost(string, tag = "2")]
    producer_name: String,
    #[prost(message, optional, tag = "7")]
    graph: Option<GraphProto>,
    #[prost(message, repeated, tag = "8")]
    opset_import: Vec<OperatorSetIdProto>,
}

/// `onnx.OperatorSetIdProto`.
#[derive(Clone, PartialEq, Message)]
struct OperatorSetIdProto {
    #[prost(string, tag = "1")]
    domain: String,
    #[prost(int64, tag = "2")]
    version: i64,
}

/// `onnx.GraphProto`.
#[derive(Clone, PartialEq, Message)]
struct GraphProto {
    #[prost(message, repeated, tag = "1")]
    node: Vec<NodeProto>,
    #[prost(string, tag = "2")]
    name: String,
    #[prost(message, repeated, tag = "5")]
    initializer: Vec<TensorProto>,
    #[prost(message, repeated, tag = "11")]
    input: Vec<ValueInfoProto>,
    #[prost(message, repeated, tag = "12")]
    output: Vec<ValueInfoProto>,
}

/// `onnx.NodeProto`.
#[derive(Clone, PartialEq, Message)]
struct NodeProto {
    #[prost(string, repeated, tag = "1")]
    input: Vec<String>,
    #[prost(string, repeated, tag = "2")]
    output: Vec<String>,
    #[prost(string, tag = "3")]
    name: String,
    #[prost(string, tag = "4")]
    op_type: String,
}

/// `onnx.TensorProto`, float data.
#[derive(Clone, PartialEq, Message)]
struct TensorProto {
    // onnx.proto is proto2: `dims` is not packed (`float_data` is, explicitly).
    #[prost(int64, repeated, packed = "false", tag = "1")]
    dims: Vec<i64>,
    #[prost(int32, tag = "2")]
    data_type: i32,
    #[prost(float, repeated, tag = "4")]
    float_data: Vec<f32>,
    #[prost(string, tag = "8")]
    name: String,
}

/// `onnx.ValueInfoProto`.
#[derive(Clone, PartialEq, Message)]
struct ValueInfoProto {
    #[prost(string, tag = "1")]
    name: String,
    #[prost(message, optional, tag = "2")]
    r#type: Option<TypeProto>,
}

/// `onnx.TypeProto`, its tensor case.
#[derive(Clone, PartialEq, Message)]
struct TypeProto {
    #[prost(message, optional, tag = "1")]
    tensor_type: Option<TensorType>,
}

/// `onnx.TypeProto.Tensor`.
#[derive(Clone, PartialEq, Message)]
struct TensorType {
    #[prost(int32, tag = "1")]
    elem_type: i32,
    #[prost(message, optional, tag = "2")]
    shape: Option<TensorShapeProto>,
}

/// `onnx.TensorShapeProto`.
#[derive(Clone, PartialEq, Message)]
struct TensorShapeProto {
    #[prost(message, repeated, tag = "1")]
    dim: Vec<Dimension>,
}

/// `onnx.TensorShapeProto.Dimension`, a fixed size.
#[derive(Clone, PartialEq, Message)]
struct Dimension {
    #[prost(int64, tag = "1")]
    dim_value: i64,
}

/// ONNX's code of float32.
const FLOAT: i32 = 1;

fn value_info(name: &str, shape: &[usize]) -> ValueInfoProto {
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorType {
                elem_type: FLOAT,
                shape: Some(TensorShapeProto {
                    dim: shape
                        .iter()
                        .map(|&d| Dimension {
                            dim_value: d as i64,
                        })
                        .collect(),
                }),
            }),
        }),
    }
}

/// Writes at `path` the model `output = features · weights + bias`: `features` float32
/// `[1, inputs]`, `weights` row-major `[inputs, outputs]`, the output `[1, outputs]`.
pub fn write_affine(path: &Path, output: &str, weights: &[f32], bias: &[f32]) {
    let outputs = bias.len();
    let inputs = weights.len() / outputs;
    assert_eq!(
        inputs * outputs,
        weights.len(),
        "weights are inputs × outputs"
    );
    let tensor = |name: &str, dims: Vec<i64>, data: &[f32]| TensorProto {
        dims,
        data_type: FLOAT,
        float_data: data.to_vec(),
        name: name.into(),
    };
    let model = ModelProto {
        ir_version: 8,
        producer_name: "tandem tests".into(),
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: 13,
        }],
        graph: Some(GraphProto {
            name: "affine".into(),
            node: vec![
                NodeProto {
                    input: vec!["features".into(), "weights".into()],
                    output: vec!["product".into()],
                    name: "matmul".into(),
                    op_type: "MatMul".into(),
                },
                NodeProto {
                    input: vec!["product".into(), "bias".into()],
                    output: vec![output.into()],
                    name: "add".into(),
                    op_type: "Add".into(),
                },
            ],
            initializer: vec![
                tensor("weights", vec![inputs as i64, outputs as i64], weights),
                tensor("bias", vec![outputs as i64], bias),
            ],
            input: vec![value_info("features", &[1, inputs])],
            output: vec![value_info(output, &[1, outputs])],
        }),
    };
    std::fs::write(path, model.encode_to_vec()).expect("writes the model");
}
