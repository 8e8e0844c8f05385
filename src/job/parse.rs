/// A job text that is not valid JSON or does not match the job format.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{}line {line}, column {column}: {message}", if path.is_empty() || path == "." { String::new() } else { format!("{path}: ") })]
pub struct ParseError {
    /// Where in the document, e.g. `fine_mesh.tets[3]` (empty at top level).
    pub path: String,
    pub line: usize,
    pub column: usize,
    pub message: String,
}

/// Parses the job JSON, naming the field path, line and column of a problem.
/// Strict (see `strict`): one JSON object and nothing after it but
/// whitespace, objects wherever the format has a struct.
pub fn parse_job(text: &str) -> Result<super::Job, ParseError> {
    let mut de = serde_json::Deserializer::from_str(text);
    let job = serde_path_to_error::deserialize(super::strict::Strict(&mut de)).map_err(|err| {
        let path = err.path().to_string();
        let inner = err.into_inner();
        ParseError {
            path,
            line: inner.line(),
            column: inner.column(),
            message: strip_position(&inner.to_string()),
        }
    })?;
    de.end().map_err(|e| ParseError {
        path: String::new(),
        line: e.line(),
        column: e.column(),
        message: "trailing characters after the job: send exactly one job object".into(),
    })?;
    Ok(job)
}

/// serde_json appends " at line L column C"; we report those separately.
fn strip_position(msg: &str) -> String {
    match msg.rfind(" at line ") {
        Some(i) => msg[..i].to_string(),
        None => msg.to_string(),
    }
}
