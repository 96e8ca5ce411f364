//! Program upload: `POST /v1/jobs` as `multipart/form-data`, the way `curl -F` sends a file.
//!
//! Parts:
//! - `program` (required): the program file, APT/CL or G-code; its format comes from the file
//!   name's extension (`.apt` `.cl` `.cls` / `.nc` `.gcode` `.ngc`) unless a `format` part names it.
//! - `format` (optional): `apt` or `gcode`.
//! - `spec` (optional): the JSON job spec without `trajectory` (machine, tool, search, …). When
//!   absent the job runs on the built-in machine with the program's `CUTTER/` and default search.
//!   Without a `name`, the job is named after the uploaded file.
//!
//! The parts become the JSON spec `{…spec, "trajectory": {"program": {format, text}}}`, which
//! then goes through the same validation as a JSON submission; the job is created only if all
//! of it is valid.

use super::ApiError;
use axum::extract::{FromRequest, Multipart, Request};
use axum::http::StatusCode;
use oga_api::spec::program_job_json;
use oga_engine::program::ProgramFormat;
use serde_json::Value;
use utoipa::ToSchema;

/// The multipart form of `POST /v1/jobs` (`curl -F program=@part.cl`); no other part is
/// accepted.
#[derive(ToSchema, serde::Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
pub struct ProgramUpload {
    /// The program file: APT/CL (`.apt` `.cl` `.cls`) or G-code (`.nc` `.gcode` `.ngc`).
    #[schema(format = Binary, value_type = String)]
    program: Vec<u8>,
    /// The JSON job spec without `trajectory`.
    spec: Option<String>,
    /// `apt` or `gcode`, when the file name does not tell.
    format: Option<String>,
}

/// Reads the parts of an upload into the JSON bytes of the job spec.
pub async fn spec_from_form(req: Request) -> Result<Vec<u8>, ApiError> {
    let mut form = Multipart::from_request(req, &())
        .await
        .map_err(|e| ApiError::Malformed(e.body_text()))?;
    let mut spec: Option<Vec<u8>> = None;
    let mut program: Option<(Option<String>, Vec<u8>)> = None;
    let mut format: Option<String> = None;
    while let Some(field) = form.next_field().await.map_err(multipart_error)? {
        let name = field.name().unwrap_or_default().to_string();
        let file_name = field.file_name().map(str::to_string);
        let bytes = field.bytes().await.map_err(multipart_error)?.to_vec();
        let slot_taken = match name.as_str() {
            "spec" => spec.replace(bytes).is_some(),
            "program" => program.replace((file_name, bytes)).is_some(),
            "format" => format
                .replace(String::from_utf8_lossy(&bytes).trim().to_string())
                .is_some(),
            _ => {
                return Err(invalid(
                    &name,
                    "unknown part; an upload has `program`, and optionally `spec` and `format`",
                ))
            }
        };
        if slot_taken {
            return Err(invalid(&name, "given twice"));
        }
    }
    let (file_name, program) = program.ok_or_else(|| invalid("program", "the part is missing"))?;
    let format = match &format {
        Some(name) => ProgramFormat::from_name(name)
            .ok_or_else(|| invalid("format", &format!("`{name}` is not `apt` or `gcode`")))?,
        None => file_name
            .as_deref()
            .and_then(ProgramFormat::from_path)
            .ok_or_else(|| {
                invalid(
                    "format",
                    &format!(
                        "cannot tell the format from the file name {:?}: name it .apt/.cl or \
                         .nc/.gcode, or add a `format` part (apt | gcode)",
                        file_name.as_deref().unwrap_or("")
                    ),
                )
            })?,
    };
    let text = String::from_utf8(program)
        .map_err(|e| invalid("program", &format!("is not UTF-8 text: {e}")))?;
    let rest = match &spec {
        None => None,
        Some(bytes) => match serde_json::from_slice::<Value>(bytes) {
            Ok(Value::Object(o)) => Some(o),
            Ok(_) => return Err(invalid("spec", "must be a JSON object")),
            Err(e) => return Err(ApiError::Malformed(format!("the `spec` part: {e}"))),
        },
    };
    if rest.as_ref().is_some_and(|o| o.contains_key("trajectory")) {
        return Err(invalid(
            "trajectory",
            "an upload's trajectory is its `program` part; leave it out of `spec`",
        ));
    }
    let mut job = program_job_json(rest, format, text);
    if let (Some(name), Value::Object(o)) = (file_name, &mut job) {
        o.entry("name").or_insert(Value::String(name));
    }
    Ok(serde_json::to_vec(&job).expect("JSON values serialise"))
}

fn invalid(field: &str, message: &str) -> ApiError {
    ApiError::Invalid {
        field: field.to_string(),
        message: message.to_string(),
    }
}

fn multipart_error(e: axum::extract::multipart::MultipartError) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::TooLarge {
            limit: super::MAX_BODY_BYTES,
        }
    } else {
        ApiError::Malformed(format!("multipart body: {}", e.body_text()))
    }
}
