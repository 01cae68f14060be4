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

/// Checks the XML declaration `<?xml version="1.x" encoding=".." standalone=".."?>`:
/// first in the document, its attributes known and in order (quick-xml
/// reads `versioo="1.0"` as a declaration without complaint).
fn declaration(
    xml: &str,
    at: u64,
    seen_root: bool,
    d: &quick_xml::events::BytesDecl<'_>,
) -> Result<(), RobotError> {
    let bad = |problem: String| Err(err(xml, at, "<?xml?>", problem));
    // A byte-order mark is the only thing allowed before it.
    let before = xml.get(..at as usize).unwrap_or("?");
    if seen_root || !before.trim_start_matches('\u{feff}').is_empty() {
        return bad("the XML declaration must come first in the file".into());
    }
    // The content is `xml version=...`: attributes start after "xml".
    let Ok(content) = std::str::from_utf8(d) else {
        return bad("the declaration is not UTF-8".into());
    };
    let attributes = quick_xml::events::attributes::Attributes::new(content, 3);
    let expected = ["version", "encoding", "standalone"];
    let mut next = 0usize;
    for a in attributes {
        let a = match a {
            Ok(a) => a,
            Err(e) => return bad(format!("bad declaration attribute: {e}")),
        };
        let key = String::from_utf8_lossy(a.key.as_ref()).into_owned();
        let value = String::from_utf8_lossy(&a.value).into_owned();
        let Some(i) = expected[next..].iter().position(|k| *k == key) else {
            return bad(format!(
                "`{key}` is not a declaration attribute here (version, encoding, standalone, in that order)"
            ));
        };
        let i = next + i;
        if next == 0 && i != 0 {
            return bad("the declaration must begin with version=\"1.0\"".into());
        }
        next = i + 1;
        let ok = match key.as_str() {
            "version" => value == "1.0" || value == "1.1",
            "encoding" => {
                value.eq_ignore_ascii_case("utf-8") || value.eq_ignore_ascii_case("us-ascii")
            }
            _ => value == "yes" || value == "no",
        };
        if !ok {
            return bad(format!(
                "{key}=\"{value}\" is not accepted (version 1.0 or 1.1, encoding UTF-8, standalone yes or no)"
            ));
        }
    }
    if next == 0 {
        return bad("the declaration has no version".into());
    }
    Ok(())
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
    // XML 1.0 `Char`: no control characters but tab, LF and CR, anywhere
    // (quick-xml passes a NUL in a comment or a byte after the root).
    if let Some((at, c)) = xml.char_indices().find(|&(_, c)| {
        ((c as u32) < 0x20 && !matches!(c, '\t' | '\n' | '\r'))
            || matches!(c, '\u{fffe}' | '\u{ffff}')
    }) {
        return Err(err(
            xml,
            at as u64,
            "xml",
            format!("character U+{:04X} is not allowed in XML", c as u32),
        ));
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
            Event::Decl(d) => {
                declaration(xml, at, seen_root, &d)?;
                continue;
            }
            // Outside the root only markup and white space may stand.
            Event::Text(t) if depth == 0 && !t.iter().all(u8::is_ascii_whitespace) => {
                return Err(err(
                    xml,
                    at,
                    "xml",
                    if seen_root {
                        "text after </robot>".into()
                    } else {
                        "text before <robot>".into()
                    },
                ));
            }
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
    fn a_damaged_xml_declaration_is_refused() {
        // Mutation round 3: `versioo="1.0"` was accepted by `kin fk`.
        for (decl, says) in [
            (r#"<?xml versioo="1.0"?>"#, "`versioo`"),
            (r#"<?xml version="2.0"?>"#, "version=\"2.0\""),
            (r#"<?xml encoding="UTF-8"?>"#, "begin with version"),
            (r#"<?xml version="1.0" encoding="EBCDIC"?>"#, "EBCDIC"),
            (r#"<?xml version="1.0" standalone="maybe"?>"#, "maybe"),
            (
                r#"<?xml standalone="yes" version="1.0"?>"#,
                "begin with version",
            ),
            (r#"<?xml?>"#, "no version"),
        ] {
            let e = problem(&OK.replace(r#"<?xml version="1.0"?>"#, decl));
            assert!(e.contains("line 1") && e.contains(says), "{decl}: {e}");
        }
        let e = problem(&format!("\n<!-- c -->\n{OK}"));
        assert!(e.contains("must come first"), "{e}");
        prescan(&OK.replace(
            r#"<?xml version="1.0"?>"#,
            r#"<?xml version="1.0" encoding="utf-8" standalone="no"?>"#,
        ))
        .unwrap();
        prescan(&format!("\u{feff}{OK}")).unwrap();
    }

    #[test]
    fn control_characters_and_text_outside_the_root_are_refused() {
        // Mutation round 5: a NUL in a comment, a backspace after </robot>.
        let e = problem(&OK.replacen("<robot", "<!-- a\0b -->\n<robot", 1));
        assert!(e.contains("line 2") && e.contains("U+0000"), "{e}");
        let e = problem(&format!("{OK}\u{8}"));
        assert!(e.contains("U+0008"), "{e}");
        let e = problem(&format!("{OK}\ntrailing words\n"));
        assert!(e.contains("text after </robot>"), "{e}");
        prescan(&format!("{OK}\n\t\r\n<!-- ok -->\n")).unwrap();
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
