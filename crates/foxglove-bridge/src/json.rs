//! Stack messages as JSON: values rebuilt from the decoded leaves' ordering keys (member
//! positions and array indices) so the nesting and the names are lcmtypes' own
//! (`arms[1].position[0]`), and a JSON schema per type built from the same `.lcm` schema, each
//! member's comment (its unit first: "us, clock of the run", "rad/s, ...") as its description,
//! the constants (flag bits, states) in the type's description.

use dualarm_bus_tools::dynamic::{Decoded, Field, Scalar, Types};
use lcmgen::{MemberType, Primitive, Struct};
use serde_json::{Map, Value, json};

/// `dualarm.arm_status_t` → the JSON schema of its messages.
pub fn schema(types: &Types, type_index: usize) -> Value {
    let s = &types.schema().structs()[type_index];
    let mut out = struct_schema(types, s);
    if let Value::Object(o) = &mut out {
        o.insert(
            "$schema".into(),
            json!("https://json-schema.org/draft/2020-12/schema"),
        );
    }
    out
}

fn doc(lines: &[String]) -> String {
    lines
        .iter()
        .map(|l| l.trim())
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

fn struct_schema(types: &Types, s: &Struct) -> Value {
    let mut properties = Map::new();
    for m in &s.members {
        let mut item = match &m.ty {
            MemberType::Primitive(p) => json!({ "type": primitive_type(*p) }),
            MemberType::Struct(t) => match types.schema().index_of(t) {
                Some(i) => struct_schema(types, &types.schema().structs()[i]),
                None => json!({ "type": "object" }),
            },
        };
        for _ in &m.dims {
            item = json!({ "type": "array", "items": item });
        }
        let description = doc(&m.doc);
        if !description.is_empty()
            && let Value::Object(o) = &mut item
        {
            o.insert("description".into(), Value::String(description));
        }
        properties.insert(m.name.clone(), item);
    }
    let mut description = doc(&s.doc);
    for c in &s.constants {
        let text = doc(&c.doc);
        description.push_str(&format!(
            "{}{} = {}{}",
            if description.is_empty() { "" } else { "; " },
            c.name,
            c.token,
            if text.is_empty() {
                String::new()
            } else {
                format!(": {text}")
            }
        ));
    }
    let mut o = Map::new();
    o.insert("title".into(), Value::String(s.name.to_string()));
    o.insert("type".into(), json!("object"));
    if !description.is_empty() {
        o.insert("description".into(), Value::String(description));
    }
    o.insert("properties".into(), Value::Object(properties));
    Value::Object(o)
}

fn primitive_type(p: Primitive) -> &'static str {
    match p {
        Primitive::Int8
        | Primitive::Int16
        | Primitive::Int32
        | Primitive::Int64
        | Primitive::Byte => "integer",
        Primitive::Float | Primitive::Double => "number",
        Primitive::Boolean => "boolean",
        Primitive::String => "string",
    }
}

fn scalar(v: &Scalar) -> Value {
    match v {
        Scalar::Int(i) => json!(i),
        // JSON has no NaN or infinity: null (serde_json's own rule for non-finite floats).
        Scalar::F32(x) => json!(f64::from(*x)),
        Scalar::F64(x) => json!(x),
        Scalar::Bool(b) => json!(b),
        Scalar::Str(s) => json!(s),
    }
}

/// The message as a JSON object with lcmtypes' member names.
pub fn value(types: &Types, decoded: &Decoded) -> Value {
    let s = &types.schema().structs()[decoded.type_index];
    struct_value(types, s, &decoded.fields, 0)
}

/// `fields` all belong to struct `s`, whose member index is at `key[depth]`.
fn struct_value(types: &Types, s: &Struct, fields: &[Field], depth: usize) -> Value {
    let mut o = Map::new();
    let mut rest = fields;
    for (m_index, m) in s.members.iter().enumerate() {
        let n = rest
            .iter()
            .take_while(|f| f.key.get(depth) == Some(&(m_index as u32)))
            .count();
        let (mine, after) = rest.split_at(n);
        rest = after;
        let nested = match &m.ty {
            MemberType::Struct(t) => types
                .schema()
                .index_of(t)
                .map(|i| &types.schema().structs()[i]),
            MemberType::Primitive(_) => None,
        };
        let v = array_value(types, nested, mine, depth + 1, m.dims.len());
        o.insert(m.name.clone(), v);
    }
    Value::Object(o)
}

/// `dims` array dimensions left, the next index at `key[depth]`.
fn array_value(
    types: &Types,
    nested: Option<&Struct>,
    fields: &[Field],
    depth: usize,
    dims: usize,
) -> Value {
    if dims == 0 {
        return match nested {
            Some(s) => struct_value(types, s, fields, depth),
            None => fields.first().map_or(Value::Null, |f| scalar(&f.value)),
        };
    }
    let mut items = Vec::new();
    let mut rest = fields;
    while let Some(first) = rest.first() {
        let index = first.key.get(depth).copied();
        let n = rest
            .iter()
            .take_while(|f| f.key.get(depth).copied() == index)
            .count();
        let (mine, after) = rest.split_at(n);
        rest = after;
        items.push(array_value(types, nested, mine, depth + 1, dims - 1));
    }
    Value::Array(items)
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcmtypes::Message;
    use lcmtypes::dualarm::{EeArmState, EeState, PlannerStatus};

    fn types() -> &'static Types {
        Types::stack().unwrap()
    }

    #[test]
    fn a_nested_message_keeps_lcmtypes_names_and_nesting() {
        let m = EeState {
            utime: 7,
            stack_id: 5,
            seq: 3,
            num_arms: 2,
            arms: (0..2)
                .map(|i| EeArmState {
                    arm_name: format!("arm{i}"),
                    arm_seq: 10 + i as i64,
                    position: [i as f64, 0.5, -1.0],
                    orientation: [1.0, 0.0, 0.0, 0.0],
                    num_joints: 2,
                    joint_position: vec![0.1, 0.2],
                    jacobian: std::array::from_fn(|r| vec![r as f64, -(r as f64)]),
                    ..Default::default()
                })
                .collect(),
            ..Default::default()
        };
        let d = types().decode(&m.encode().unwrap()).unwrap();
        let v = value(types(), &d);
        assert_eq!(v["utime"], json!(7));
        assert_eq!(v["arms"][1]["arm_name"], json!("arm1"));
        assert_eq!(v["arms"][1]["arm_seq"], json!(11));
        assert_eq!(v["arms"][1]["position"], json!([1.0, 0.5, -1.0]));
        assert_eq!(v["arms"][0]["jacobian"][5], json!([5.0, -5.0]));
        assert_eq!(v["arms"][0]["jacobian"].as_array().unwrap().len(), 6);
    }

    #[test]
    fn empty_arrays_and_non_finite_numbers_stay_json() {
        let m = PlannerStatus {
            phi: f64::NAN,
            ..Default::default()
        };
        let d = types().decode(&m.encode().unwrap()).unwrap();
        let v = value(types(), &d);
        assert_eq!(v["e"], json!([]));
        assert_eq!(v["phi"], Value::Null);
        let text = serde_json::to_string(&v).unwrap();
        assert!(serde_json::from_str::<Value>(&text).is_ok());
    }

    #[test]
    fn schemas_name_every_member_with_its_unit() {
        let t = types();
        let i = t
            .schema()
            .structs()
            .iter()
            .position(|s| s.name.to_string() == "dualarm.arm_status_t")
            .unwrap();
        let s = schema(t, i);
        let utime = s["properties"]["utime"]["description"].as_str().unwrap();
        assert!(utime.starts_with("us"), "{utime}");
        assert_eq!(s["properties"]["position"]["type"], json!("array"));
        assert!(
            s["properties"]["velocity"]["description"]
                .as_str()
                .unwrap()
                .starts_with("rad/s")
        );
        assert!(
            s["description"]
                .as_str()
                .unwrap()
                .contains("FLAG_RETRY = 64")
        );
        // Nested types are inlined with their own members.
        let j = t
            .schema()
            .structs()
            .iter()
            .position(|s| s.name.to_string() == "dualarm.ee_state_t")
            .unwrap();
        let ee = schema(t, j);
        let pos = &ee["properties"]["arms"]["items"]["properties"]["position"];
        assert!(
            pos["description"].as_str().unwrap().starts_with("m,"),
            "{pos}"
        );
        // Every member of every type appears.
        for (k, st) in t.schema().structs().iter().enumerate() {
            let s = schema(t, k);
            for m in &st.members {
                assert!(
                    s["properties"].get(&m.name).is_some(),
                    "{} {}",
                    st.name,
                    m.name
                );
            }
        }
    }
}
