//! The reconstruction pipeline: stages from a capture to garment sequences, with progress and cancel.
//! Knows nothing of HTTP or SQL; the service drives it through one call.
