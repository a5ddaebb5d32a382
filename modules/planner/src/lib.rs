//! dualarm planner module
