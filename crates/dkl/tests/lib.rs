//! The integration tests of `dkl`, in one binary (modules in `cases/`).

mod cases;
