//! The dualarm stack's LCM message types, generated from lcmtypes/*.lcm at build time
