//! What a URDF may still hold of xacro, ROS's macro language, before it is parsed: the
//! `$(optenv NAME default)` and `$(env NAME)` substitutions are expanded from the environment
//! (as xacro would); anything else of xacro (`${…}` expressions, `$(find …)`, `<xacro:…>`
//! elements) is an error that names its line and says to run xacro first.

use std::borrow::Cow;
use std::path::Path;

use crate::description::UrdfError;

/// `text` with its environment substitutions expanded, or the first piece of xacro that only
/// xacro itself can expand.
pub fn expand<'a>(text: &'a str, file: &Path) -> Result<Cow<'a, str>, UrdfError> {
    expand_with(text, file, |name| std::env::var(name).ok())
}

/// [`expand`] reading variables through `var` (tests pass their own environment).
pub fn expand_with<'a>(
    text: &'a str,
    file: &Path,
    var: impl Fn(&str) -> Option<String>,
) -> Result<Cow<'a, str>, UrdfError> {
    let xacro = |at: usize, detail: String| UrdfError::Xacro {
        file: file.to_path_buf(),
        line: line_of(text, at),
        detail,
    };
    let comments = comments(text);
    if let Some(at) = find_outside(text, "<xacro:", &comments) {
        let element: String = text[at + 1..]
            .chars()
            .take_while(|c| !c.is_whitespace() && *c != '>' && *c != '/')
            .collect();
        return Err(xacro(at, format!("a <{element}> element")));
    }
    if let Some(at) = find_outside(text, "${", &comments) {
        return Err(xacro(
            at,
            format!("the expression {}", snippet(&text[at..])),
        ));
    }
    if find_outside(text, "$(", &comments).is_none() {
        return Ok(Cow::Borrowed(text));
    }
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find("$(") {
        let at = text.len() - rest.len() + start;
        out.push_str(&rest[..start]);
        if in_comment(&comments, at) {
            // Commented out (generated URDFs keep their xacro source in comments): as is.
            out.push_str("$(");
            rest = &rest[start + 2..];
            continue;
        }
        let Some(len) = rest[start..].find(')') else {
            return Err(xacro(
                at,
                format!("an unclosed {}", snippet(&rest[start..])),
            ));
        };
        let inner = &rest[start + 2..start + len];
        let mut words = inner.split_whitespace();
        match (words.next(), words.next()) {
            (Some("optenv"), Some(name)) => {
                let default: Vec<&str> = words.collect();
                out.push_str(&var(name).unwrap_or_else(|| default.join(" ")));
            }
            (Some("env"), Some(name)) if words.next().is_none() => match var(name) {
                Some(value) => out.push_str(&value),
                None => {
                    return Err(xacro(
                        at,
                        format!("$(env {name}), and the environment variable {name} is not set"),
                    ));
                }
            },
            _ => return Err(xacro(at, format!("the substitution $({inner})"))),
        }
        rest = &rest[start + len + 1..];
    }
    out.push_str(rest);
    Ok(Cow::Owned(out))
}

/// The byte ranges of the XML comments in `text` (an unclosed one runs to the end).
fn comments(text: &str) -> Vec<std::ops::Range<usize>> {
    let mut ranges = Vec::new();
    let mut from = 0;
    while let Some(start) = text[from..].find("<!--").map(|i| from + i) {
        let end = text[start + 4..]
            .find("-->")
            .map_or(text.len(), |i| start + 4 + i + 3);
        ranges.push(start..end);
        from = end;
    }
    ranges
}

fn in_comment(comments: &[std::ops::Range<usize>], at: usize) -> bool {
    comments.iter().any(|r| r.contains(&at))
}

/// The first `pattern` in `text` outside its comments.
fn find_outside(text: &str, pattern: &str, comments: &[std::ops::Range<usize>]) -> Option<usize> {
    text.match_indices(pattern)
        .map(|(at, _)| at)
        .find(|&at| !in_comment(comments, at))
}

/// The 1-based line of byte offset `at`.
pub(crate) fn line_of(text: &str, at: usize) -> usize {
    text[..at].bytes().filter(|&b| b == b'\n').count() + 1
}

/// The start of `text`, up to the end of its expression or 40 characters.
fn snippet(text: &str) -> String {
    let end = text
        .find(['}', ')'])
        .map(|i| i + 1)
        .unwrap_or(text.len())
        .min(text.char_indices().nth(40).map_or(text.len(), |(i, _)| i));
    text[..end].to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(name: &str) -> Option<String> {
        (name == "ARM_PREFIX").then(|| "left_".to_string())
    }

    #[test]
    fn environment_substitutions_expand_and_the_rest_names_its_line() {
        let file = Path::new("robot.urdf");
        let text = "<robot name=\"$(optenv ARM_PREFIX)arm\">\n<link name=\"$(optenv BASE base link)\"/>\n<joint name=\"$(env ARM_PREFIX)j\"/>";
        assert_eq!(
            expand_with(text, file, env).expect("expands"),
            "<robot name=\"left_arm\">\n<link name=\"base link\"/>\n<joint name=\"left_j\"/>"
        );
        let unset = expand_with("<robot>\n\n<link name=\"$(env HOME_LINK)\"/>", file, env)
            .expect_err("unset");
        assert_eq!(
            unset.to_string(),
            "robot.urdf: line 3: this is a xacro file: run xacro first ($(env HOME_LINK), and the environment variable HOME_LINK is not set)"
        );
        for (text, line, what) in [
            (
                "<robot>\n<xacro:include filename=\"a.xacro\"/>",
                2,
                "<xacro:include>",
            ),
            ("<robot>\n\n<origin xyz=\"${l/2} 0 0\"/>", 3, "${l/2}"),
            ("<mesh filename=\"$(find pkg)/m.stl\"/>", 1, "$(find pkg)"),
        ] {
            let e = expand_with(text, file, env).expect_err("xacro");
            let message = e.to_string();
            assert!(
                message.contains(&format!("line {line}:"))
                    && message.contains("run xacro first")
                    && message.contains(what),
                "{message}"
            );
        }
        assert!(matches!(
            expand_with("<robot name=\"plain\"/>", file, env),
            Ok(Cow::Borrowed(_))
        ));
    }

    #[test]
    fn xacro_left_in_comments_is_left_alone() {
        // As xacro writes its output: the source's macros commented out, e.g. UFactory's
        // generated xarm6_with_gripper.urdf.
        let text = "<robot name=\"xarm6\">\n  <!-- <xacro:load_gripper attach_to=\"$(arg prefix)link6\" /> -->\n  <link name=\"$(optenv ARM_PREFIX)base\"/>\n<!-- ${unclosed";
        assert_eq!(
            expand_with(text, Path::new("robot.urdf"), env).expect("expands"),
            "<robot name=\"xarm6\">\n  <!-- <xacro:load_gripper attach_to=\"$(arg prefix)link6\" /> -->\n  <link name=\"left_base\"/>\n<!-- ${unclosed"
        );
    }
}
