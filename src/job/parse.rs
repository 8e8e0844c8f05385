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
pub fn parse_job(text: &str) -> Result<super::Job, ParseError> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|err| {
        let path = err.path().to_string();
        let inner = err.into_inner();
        ParseError {
            path,
            line: inner.line(),
            column: inner.column(),
            message: strip_position(&inner.to_string()),
        }
    })
}

/// serde_json appends " at line L column C"; we report those separately.
fn strip_position(msg: &str) -> String {
    match msg.rfind(" at line ") {
        Some(i) => msg[..i].to_string(),
        None => msg.to_string(),
    }
}
