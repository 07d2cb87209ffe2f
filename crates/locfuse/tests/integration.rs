//! Integration tests of the `locfuse` binary.
