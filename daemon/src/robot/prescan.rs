//! A pass over URDF text before urdf-rs sees it: bounds (size, nesting
//! depth) and the checks whose errors must name a line.
//!
//! urdf-rs deserialises recursively (100,000 nested elements overflow the
//! stack, which no `catch_unwind` catches), accepts a document whose root
//! is not `<robot>`, and reports a malformed `xyz` without the line or the
//! joint. This streaming pass (quick-xml, no recursion) refuses those
//! first, naming the line and the enclosing joint or link.

use quick_xml::Reader;
use quick_xml::events::{BytesStart, Event};

use super::RobotError;

/// The largest URDF accepted, bytes (the built-in ones are under 30 KiB;
/// meshes are referenced, not embedded).
pub const MAX_URDF_BYTES: usize = 4 << 20;

/// The deepest element nesting accepted (a URDF needs 4: robot, joint,
/// limit; links with visuals 6).
pub const MAX_URDF_DEPTH: usize = 32;

/// The largest |coordinate| of a joint or link origin, m: a robot is
/// metres, not 1e308 (the IK then reports "missed by inf mm").
pub const MAX_ORIGIN_M: f64 = 100.0;

/// The largest |angle| of an origin's `rpy`, rad.
pub const MAX_RPY_RAD: f64 = 100.0;

/// 1-based line of byte `offset` in `text`.
fn line_of(text: &str, offset: u64) -> usize {
    let end = (offset as usize).min(text.len());
    text.as_bytes()[..end]
        .iter()
        .filter(|b| **b == b'\n')
        .count()
        + 1
}

fn err(text: &str, offset: u64, element: &str, problem: String) -> RobotError {
    RobotError::Xml {
        line: line_of(text, offset),
        element: element.to_owned(),
        problem,
    }
}

/// The element's `name` attribute, if any.
fn name_attr(e: &BytesStart<'_>) -> Option<String> {
    e.attributes()
        .flatten()
        .find(|a| a.key.as_ref() == b"name")
        .and_then(|a| a.unescape_value().ok().map(|v| v.into_owned()))
}

/// Checks `xml` (see the module docs).
///
/// # Errors
/// [`RobotError::Xml`] with the line and element, or
/// [`RobotError::TooLarge`].
pub fn prescan(xml: &str) -> Result<(), RobotError> {
    if xml.len() > MAX_URDF_BYTES {
        return Err(RobotError::TooLarge {
            bytes: xml.len(),
            limit: MAX_URDF_BYTES,
        });
    }
    let mut reader = Reader::from_str(xml);
    let mut depth = 0usize;
    let mut seen_root = false;
    // The innermost joint or link, for messages.
    let mut owner: Vec<(usize, String)> = Vec::new();
    loop {
        let at = reader.buffer_position();
        let event = reader.read_event().map_err(|e| {
            err(
                xml,
                reader.error_position(),
                "xml",
                format!("malformed XML: {e}"),
            )
        })?;
        let (e, empty) = match event {
            Event::Start(e) => (e, false),
            Event::Empty(e) => (e, true),
            Event::End(_) => {
                if owner.last().is_some_and(|(d, _)| *d == depth) {
                    owner.pop();
                }
                depth = depth.saturating_sub(1);
                continue;
            }
            Event::Eof => break,
            _ => continue,
        };
        let tag = String::from_utf8_lossy(e.name().as_ref()).into_owned();
        if !seen_root {
            if tag != "robot" {
                return Err(err(
                    xml,
                    at,
                    &tag,
                    format!("the root element is <{tag}>; a URDF's is <robot>"),
                ));
            }
            seen_root = true;
        } else if depth == 0 {
            return Err(err(
                xml,
                at,
                &tag,
                "a second root element after </robot>".into(),
            ));
        }
        if !empty {
            depth += 1;
            if depth > MAX_URDF_DEPTH {
                return Err(err(
                    xml,
                    at,
                    &tag,
                    format!("elements nested deeper than {MAX_URDF_DEPTH}"),
                ));
            }
        }
        if (tag == "joint" || tag == "link") && !empty {
            owner.push((
                depth,
                format!("{tag} `{}`", name_attr(&e).unwrap_or_default()),
            ));
        }
        let whose = || {
            owner
                .last()
                .map_or_else(|| format!("<{tag}>"), |(_, o)| format!("<{tag}> of {o}"))
        };
        if matches!(tag.as_str(), "origin" | "axis") {
            for a in e.attributes() {
                let a = a.map_err(|x| err(xml, at, &whose(), format!("bad attribute: {x}")))?;
                let key = a.key.as_ref();
                if key != b"xyz" && key != b"rpy" {
                    continue;
                }
                let key = String::from_utf8_lossy(key).into_owned();
                let value = a
                    .unescape_value()
                    .map_err(|x| err(xml, at, &whose(), format!("{key}: {x}")))?;
                let parts: Vec<&str> = value.split_whitespace().collect();
                let numbers: Vec<f64> = parts.iter().filter_map(|p| p.parse().ok()).collect();
                if parts.len() != 3 || numbers.len() != 3 {
                    return Err(err(
                        xml,
                        at,
                        &whose(),
                        format!("{key}=\"{value}\" must be three numbers"),
                    ));
                }
                if tag == "axis" {
                    // A zero or non-finite axis is the chain builder's
                    // BadAxis, which names the joint.
                    continue;
                }
                let limit = if key == "rpy" {
                    MAX_RPY_RAD
                } else {
                    MAX_ORIGIN_M
                };
                if let Some(v) = numbers
                    .iter()
                    .find(|v| !(v.is_finite() && v.abs() <= limit))
                {
                    return Err(err(
                        xml,
                        at,
                        &whose(),
                        format!("{key} component {v} is not finite or beyond +-{limit}"),
                    ));
                }
            }
        }
    }
    if !seen_root {
        return Err(err(xml, 0, "xml", "no <robot> element".into()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: &str = r#"<?xml version="1.0"?>
<robot name="r">
  <link name="base"/>
  <link name="tip"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="tip"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/>
  </joint>
</robot>"#;

    fn problem(xml: &str) -> String {
        prescan(xml).unwrap_err().to_string()
    }

    #[test]
    fn a_plain_urdf_and_the_built_in_ones_pass() {
        prescan(OK).unwrap();
        prescan(super::super::PANDA_URDF).unwrap();
        prescan(super::super::UR5_URDF).unwrap();
    }

    #[test]
    fn deep_nesting_is_refused_without_recursion() {
        let deep = format!(
            "<robot>{}{}</robot>",
            "<a>".repeat(100_000),
            "</a>".repeat(100_000)
        );
        let e = problem(&deep);
        assert!(
            e.contains("nested deeper than 32") && e.contains("line 1"),
            "{e}"
        );
    }

    #[test]
    fn a_root_that_is_not_robot_and_malformed_xml_name_their_line() {
        let e = problem("<?xml version=\"1.0\"?>\n<sdf/>");
        assert!(e.contains("line 2") && e.contains("<sdf>"), "{e}");
        let e = problem(&OK.replace("</joint>", ""));
        assert!(e.contains("malformed XML"), "{e}");
        let e = problem("");
        assert!(e.contains("no <robot>"), "{e}");
    }

    #[test]
    fn a_bad_vector_names_the_line_and_the_joint() {
        let e = problem(&OK.replace(r#"<axis xyz="0 0 1"/>"#, r#"<axis xyz="0 1"/>"#));
        assert!(
            e.contains("line 8") && e.contains("joint `j1`") && e.contains("three numbers"),
            "{e}"
        );
        let e = problem(&OK.replace(r#"xyz="0 0 0.1""#, r#"xyz="0 0 1e308""#));
        assert!(e.contains("line 7") && e.contains("beyond +-100"), "{e}");
        let e = problem(&OK.replace(r#"rpy="0 0 0""#, r#"rpy="0 nan 0""#));
        assert!(e.contains("rpy component NaN"), "{e}");
    }

    #[test]
    fn an_oversized_file_is_refused_before_it_is_read() {
        let big = format!("<robot>{}</robot>", " ".repeat(MAX_URDF_BYTES));
        assert!(matches!(prescan(&big), Err(RobotError::TooLarge { .. })));
    }
}
