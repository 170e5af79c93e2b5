//! The test modules.

mod support;
mod table_3_2;
