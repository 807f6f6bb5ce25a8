//! hire-robot — under construction; see the crate description.
