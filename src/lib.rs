//! Root package of the AROS workspace: it only holds the end-to-end tests in `tests/`.
