//! locfuse (in progress).
