//! Integration tests of `mm`, in one binary (the modules live in `cases/`,
//! which cargo does not treat as separate test targets).

mod cases;
