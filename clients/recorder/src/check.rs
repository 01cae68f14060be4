//! A minimal JSON-schema checker for the subset the recorder's schemas use:
//! `type` (object, array, string, number, integer, boolean), `properties`,
//! `required`, `items`, `minimum`, `maximum`, `minItems`, `maxItems` and
//! `oneOf` of `const`s (enums). Unknown keywords are ignored. Used by the
//! tests to check every JSON message of a recording against its channel's
//! schema; small enough to keep a JSON-schema crate out of the tree.
//!
//! ```
//! use apprentice_recorder::check::check;
//! let schema = serde_json::json!({"type": "object", "required": ["sec"],
//!     "properties": {"sec": {"type": "integer", "minimum": 0}}});
//! assert!(check(&schema, &serde_json::json!({"sec": 3})).is_ok());
//! assert!(check(&schema, &serde_json::json!({"sec": -3})).is_err());
//! assert!(check(&schema, &serde_json::json!({})).is_err());
//! ```

use serde_json::Value;

/// A value that breaks its schema: where (a JSON pointer) and what.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{path}: {problem}")]
pub struct Violation {
    /// JSON pointer of the offending value (`/joints/3/position`).
    pub path: String,
    /// What is wrong.
    pub problem: String,
}

/// Checks `value` against `schema`.
///
/// # Errors
/// The first [`Violation`] found.
pub fn check(schema: &Value, value: &Value) -> Result<(), Violation> {
    check_at(schema, value, &mut String::new())
}

fn fail(path: &str, problem: String) -> Result<(), Violation> {
    Err(Violation {
        path: if path.is_empty() {
            "/".into()
        } else {
            path.into()
        },
        problem,
    })
}

fn type_ok(ty: &str, v: &Value) -> bool {
    match ty {
        "object" => v.is_object(),
        "array" => v.is_array(),
        "string" => v.is_string(),
        "number" => v.is_number(),
        "integer" => v.is_i64() || v.is_u64(),
        "boolean" => v.is_boolean(),
        "null" => v.is_null(),
        _ => true,
    }
}

fn check_at(schema: &Value, value: &Value, path: &mut String) -> Result<(), Violation> {
    let Some(s) = schema.as_object() else {
        return Ok(());
    };
    if let Some(ty) = s.get("type").and_then(Value::as_str)
        && !type_ok(ty, value)
    {
        return fail(path, format!("expected {ty}, got {value}"));
    }
    if let Some(n) = value.as_f64() {
        if let Some(min) = s.get("minimum").and_then(Value::as_f64)
            && n < min
        {
            return fail(path, format!("{n} is below the minimum {min}"));
        }
        if let Some(max) = s.get("maximum").and_then(Value::as_f64)
            && n > max
        {
            return fail(path, format!("{n} is above the maximum {max}"));
        }
    }
    if let Some(options) = s.get("oneOf").and_then(Value::as_array) {
        let consts: Vec<&Value> = options.iter().filter_map(|o| o.get("const")).collect();
        if consts.len() == options.len() && !consts.contains(&value) {
            return fail(path, format!("{value} is none of {consts:?}"));
        }
    }
    if let Some(obj) = value.as_object() {
        if let Some(req) = s.get("required").and_then(Value::as_array) {
            for k in req.iter().filter_map(Value::as_str) {
                if !obj.contains_key(k) {
                    return fail(path, format!("required property {k:?} is missing"));
                }
            }
        }
        if let Some(props) = s.get("properties").and_then(Value::as_object) {
            for (k, sub) in props {
                if let Some(v) = obj.get(k) {
                    let len = path.len();
                    path.push('/');
                    path.push_str(k);
                    check_at(sub, v, path)?;
                    path.truncate(len);
                }
            }
        }
    }
    if let Some(arr) = value.as_array() {
        if let Some(min) = s.get("minItems").and_then(Value::as_u64)
            && (arr.len() as u64) < min
        {
            return fail(
                path,
                format!("{} items, at least {min} required", arr.len()),
            );
        }
        if let Some(max) = s.get("maxItems").and_then(Value::as_u64)
            && (arr.len() as u64) > max
        {
            return fail(path, format!("{} items, at most {max} allowed", arr.len()));
        }
        if let Some(items) = s.get("items") {
            for (i, v) in arr.iter().enumerate() {
                let len = path.len();
                path.push_str(&format!("/{i}"));
                check_at(items, v, path)?;
                path.truncate(len);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn violations_name_the_path() {
        let schema = json!({"type": "object", "properties": {"joints": {"type": "array",
            "items": {"type": "object", "required": ["name"],
                      "properties": {"position": {"type": "number"}}}}}});
        let v = json!({"joints": [{"name": "a", "position": 1.0}, {"name": "b", "position": "x"}]});
        let e = check(&schema, &v).unwrap_err();
        assert_eq!(e.path, "/joints/1/position");
        let v = json!({"joints": [{"position": 1.0}]});
        assert_eq!(check(&schema, &v).unwrap_err().path, "/joints/0");
    }

    #[test]
    fn enums_and_bounds_are_checked() {
        let schema = json!({"type": "integer", "oneOf": [{"const": 0}, {"const": 1}]});
        assert!(check(&schema, &json!(1)).is_ok());
        assert!(check(&schema, &json!(2)).is_err());
        assert!(check(&json!({"type": "integer"}), &json!(1.5)).is_err());
        let fixed = json!({"type": "array", "minItems": 2, "maxItems": 2});
        assert!(check(&fixed, &json!([1, 2])).is_ok());
        assert!(check(&fixed, &json!([1])).is_err());
        assert!(check(&json!({"maximum": 9}), &json!(10)).is_err());
    }
}
