//! Integration tests, one binary (links once).

mod physics;
