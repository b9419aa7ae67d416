//! The YAML subset the official model configs are written in (yacs style): nested block
//! mappings by indentation, flow lists `[a, b]`, block lists `- a`, scalars (integers,
//! floats, `True`/`False`, `None`/`null`, quoted or bare strings) and `#` comments.
//! Anchors, multi-line strings and flow mappings are refused by name.

use serde_json::{Map, Value};

/// Deepest nesting of mappings and block lists accepted. The official configs nest four
/// levels; the bound keeps the recursive reader (and serde_json after it, whose own limit
/// is 128) far from the end of the stack.
pub const MAX_DEPTH: usize = 32;

/// Converts config YAML to the JSON value [`crate::ModelConfig`] reads.
///
/// # Errors
/// A message naming the line and what is not understood, including nesting deeper than
/// [`MAX_DEPTH`] and numbers that are not finite.
pub fn to_json(text: &str) -> Result<Value, String> {
    let lines: Vec<(usize, usize, &str)> = text
        .lines()
        .enumerate()
        .filter_map(|(n, raw)| {
            let content = strip_comment(raw).trim_end();
            let body = content.trim_start();
            (!body.is_empty() && body != "---").then(|| (n + 1, content.len() - body.len(), body))
        })
        .collect();
    let mut pos = 0;
    let value = block(&lines, &mut pos, 0, 0)?;
    match lines.get(pos) {
        None => Ok(value),
        Some((n, _, _)) => Err(format!("line {n}: unexpected indentation")),
    }
}

/// `#` outside quotes starts a comment.
fn strip_comment(line: &str) -> &str {
    let mut quote = None;
    for (i, c) in line.char_indices() {
        match (quote, c) {
            (None, '"' | '\'') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            (None, '#') if i == 0 || line[..i].ends_with([' ', '\t']) => return &line[..i],
            _ => {}
        }
    }
    line
}

/// One block (a mapping or a list) whose lines are indented exactly `indent`, `depth`
/// blocks deep.
fn block(
    lines: &[(usize, usize, &str)],
    pos: &mut usize,
    indent: usize,
    depth: usize,
) -> Result<Value, String> {
    let Some(&(line, first_indent, first)) = lines.get(*pos) else {
        return Ok(Value::Null);
    };
    if depth > MAX_DEPTH {
        return Err(format!(
            "line {line}: nested more than {MAX_DEPTH} levels deep"
        ));
    }
    if first_indent != indent {
        return Ok(Value::Null);
    }
    if first.starts_with("- ") || first == "-" {
        let mut items = Vec::new();
        while let Some(&(n, ind, body)) = lines.get(*pos) {
            if ind != indent || !(body.starts_with("- ") || body == "-") {
                break;
            }
            *pos += 1;
            let rest = body[1..].trim();
            if rest.is_empty() {
                items.push(nested(lines, pos, indent, depth)?);
            } else {
                items.push(scalar_or_flow(rest, n)?);
            }
        }
        return Ok(Value::Array(items));
    }
    let mut map = Map::new();
    while let Some(&(n, ind, body)) = lines.get(*pos) {
        if ind < indent {
            break;
        }
        if ind > indent {
            return Err(format!("line {n}: unexpected indentation"));
        }
        let Some((key, rest)) = split_key(body) else {
            return Err(format!("line {n}: expected `KEY: value`, found `{body}`"));
        };
        *pos += 1;
        let value = if rest.is_empty() {
            nested(lines, pos, indent, depth)?
        } else {
            scalar_or_flow(rest, n)?
        };
        if map.insert(key.to_owned(), value).is_some() {
            return Err(format!("line {n}: key `{key}` appears twice"));
        }
    }
    Ok(Value::Object(map))
}

/// The block under a key or list item at `indent` (more indented), or null when none.
fn nested(
    lines: &[(usize, usize, &str)],
    pos: &mut usize,
    indent: usize,
    depth: usize,
) -> Result<Value, String> {
    match lines.get(*pos) {
        Some(&(_, ind, _)) if ind > indent => block(lines, pos, ind, depth + 1),
        _ => Ok(Value::Null),
    }
}

fn split_key(body: &str) -> Option<(&str, &str)> {
    let (key, rest) = body.split_once(':')?;
    if !(rest.is_empty() || rest.starts_with([' ', '\t'])) {
        return None;
    }
    let key = key.trim().trim_matches(|c| c == '"' || c == '\'');
    (!key.is_empty()).then(|| (key, rest.trim()))
}

fn scalar_or_flow(text: &str, line: usize) -> Result<Value, String> {
    if let Some(inner) = text.strip_prefix('[') {
        let inner = inner
            .strip_suffix(']')
            .ok_or_else(|| format!("line {line}: a flow list must close on its line"))?;
        if inner.contains('[') || inner.contains('{') {
            return Err(format!(
                "line {line}: nested flow collections are not supported"
            ));
        }
        if inner.trim().is_empty() {
            return Ok(Value::Array(Vec::new()));
        }
        return inner.split(',').map(|s| scalar(s.trim(), line)).collect();
    }
    scalar(text, line)
}

fn scalar(text: &str, line: usize) -> Result<Value, String> {
    if text.starts_with(['{', '&', '*', '|', '>', '!']) {
        return Err(format!(
            "line {line}: `{text}`: this YAML feature is not supported"
        ));
    }
    for q in ['"', '\''] {
        if let Some(inner) = text.strip_prefix(q) {
            return inner
                .strip_suffix(q)
                .map(|s| Value::String(s.to_owned()))
                .ok_or_else(|| format!("line {line}: unterminated string `{text}`"));
        }
    }
    Ok(match text {
        "True" | "true" | "TRUE" => Value::Bool(true),
        "False" | "false" | "FALSE" => Value::Bool(false),
        "None" | "null" | "Null" | "NULL" | "~" => Value::Null,
        _ => {
            if let Ok(i) = text.parse::<i64>() {
                Value::from(i)
            } else if let Some(f) = parse_float(text) {
                // JSON has no infinity: `1e999` would silently become null.
                if !f.is_finite() {
                    return Err(format!("line {line}: `{text}` is not a finite number"));
                }
                Value::from(f)
            } else {
                Value::String(text.to_owned())
            }
        }
    })
}

/// Floats as Python's YAML loader reads them in these configs (`0.`, `1e-6`, `.5`).
fn parse_float(text: &str) -> Option<f64> {
    let looks_numeric = text
        .chars()
        .all(|c| c.is_ascii_digit() || matches!(c, '.' | 'e' | 'E' | '+' | '-'))
        && text.chars().any(|c| c.is_ascii_digit());
    looks_numeric.then(|| text.parse::<f64>().ok()).flatten()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_official_style() {
        let text = "NAME: UniCorrn\nIMG_SIZE: [ 512, 384 ]\nBACKBONE:\n  IMAGE:\n    DEPTH: 24  # c\n    DROP_PATH: 0.\n    QK_SCALE: None\n    ACT: \"gelu\"\n  ORDER: [ \"z\", \"z-trans\" ]\n  FLAG: True\nLIST:\n  - 1\n  - 2\n";
        let v = to_json(text).unwrap();
        assert_eq!(v["NAME"], "UniCorrn");
        assert_eq!(v["IMG_SIZE"], serde_json::json!([512, 384]));
        assert_eq!(v["BACKBONE"]["IMAGE"]["DEPTH"], 24);
        assert_eq!(v["BACKBONE"]["IMAGE"]["DROP_PATH"], 0.0);
        assert!(v["BACKBONE"]["IMAGE"]["QK_SCALE"].is_null());
        assert_eq!(v["BACKBONE"]["IMAGE"]["ACT"], "gelu");
        assert_eq!(v["BACKBONE"]["ORDER"], serde_json::json!(["z", "z-trans"]));
        assert_eq!(v["BACKBONE"]["FLAG"], true);
        assert_eq!(v["LIST"], serde_json::json!([1, 2]));
    }

    #[test]
    fn refuses_what_it_does_not_read_by_line() {
        for (text, line) in [
            ("A: 1\n   B: 2\n", "line 2"),
            ("A: [1, 2\n", "line 1"),
            ("A: &x 1\n", "line 1"),
            ("A: 1\nA: 2\n", "line 2"),
            ("just text\n", "line 1"),
            ("A: 1e999\n", "line 1"),
        ] {
            let e = to_json(text).unwrap_err();
            assert!(e.contains(line), "{text:?}: {e}");
        }
    }

    #[test]
    fn deep_nesting_is_refused_by_line_not_by_the_stack() {
        let mut text = String::new();
        for level in 0..10_000 {
            text.push_str(&" ".repeat(level));
            text.push_str("A:\n");
        }
        let e = to_json(&text).unwrap_err();
        assert!(
            e.contains(&format!("line {}", MAX_DEPTH + 2)) && e.contains("nested"),
            "{e}"
        );
        // Block lists nest the same way.
        let mut text = String::new();
        for level in 0..10_000 {
            text.push_str(&" ".repeat(2 * level));
            text.push_str("-\n");
        }
        assert!(to_json(&text).unwrap_err().contains("nested"));
    }

    /// Writes a JSON value in the official configs' style (block mappings, flow lists).
    fn emit(v: &Value, indent: usize, out: &mut String) {
        let pad = " ".repeat(indent);
        let Value::Object(map) = v else { return };
        for (k, v) in map {
            match v {
                Value::Object(_) => {
                    out.push_str(&format!("{pad}{k}:\n"));
                    emit(v, indent + 2, out);
                }
                Value::Array(items) => {
                    let items: Vec<String> = items.iter().map(flow).collect();
                    out.push_str(&format!("{pad}{k}: [ {} ]  # a list\n", items.join(", ")));
                }
                other => out.push_str(&format!("{pad}{k}: {}\n", flow(other))),
            }
        }
    }

    fn flow(v: &Value) -> String {
        match v {
            Value::Bool(true) => "True".into(),
            Value::Bool(false) => "False".into(),
            Value::Null => "None".into(),
            Value::String(s) => format!("\"{s}\""),
            other => other.to_string(),
        }
    }

    #[test]
    fn the_shipped_presets_read_back_from_yaml() {
        for text in [
            include_str!("../../model/presets/large-stage2.json"),
            include_str!("../../model/presets/tiny.json"),
        ] {
            let preset: Value = serde_json::from_str(text).unwrap();
            let mut yaml = String::from("# written by the test\n");
            emit(&preset, 0, &mut yaml);
            let value = to_json(&yaml).unwrap();
            assert_eq!(value, preset, "{yaml}");
            // And to the same typed config, every field of it (the official ones the model
            // does not read included).
            assert_eq!(
                crate::ModelConfig::from_value(value).unwrap(),
                crate::ModelConfig::from_json(text).unwrap()
            );
        }
    }
}
