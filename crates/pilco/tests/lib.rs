//! Integration tests of `pilco`, in one binary (modules in `cases/`).

mod cases;
