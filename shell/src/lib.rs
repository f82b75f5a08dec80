//! dembpo: the std shell around dembpo-core.
