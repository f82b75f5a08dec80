//! dembpo-core: the allocation-free, `no_std` part of dembpo.
#![no_std]
