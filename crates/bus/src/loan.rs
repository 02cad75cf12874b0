//! A frame's loan without iceoryx2's default-initialisation of every place: the one
//! `unsafe` of lidarflow-bus, here alone (the workspace denies `unsafe_code`).
//!
//! Why: a stage does not know its frame's size before it has written it, so it loans
//! the topic's `max_points` places (a VLP-16 topic without a return mode: 61 k points,
//! 1.5 MB) and sends the ones it wrote. iceoryx2's safe `loan_slice` first writes a
//! default value into every place: a `memset` of the whole sample per frame and stage,
//! a second write of memory the stage then writes itself (13 % of a replaying VLP-16
//! source's CPU, `perf`). `loan_slice_uninit` skips it; iceoryx2 offers no safe way to
//! turn a partly written uninitialised sample into a sendable one, hence `assume_init`.
#![allow(unsafe_code)]

use std::mem::MaybeUninit;

use iceoryx2::sample_mut::SampleMut;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use lidarflow_cloud::FrameHeader;

use crate::frames::Item;
use crate::Service;

/// The loaned `sample` as a sample of `T`s, its places holding whatever its memory holds.
pub(crate) fn places<T: Item>(
    sample: SampleMutUninit<Service, [MaybeUninit<T>], FrameHeader>,
) -> SampleMut<Service, [T], FrameHeader> {
    // SAFETY: `assume_init` needs every place to hold a valid `T`.
    // - The places are a chunk of iceoryx2's data segment: shared memory mapped with
    //   `mmap`, whose bytes are defined (zero pages until first written, then the bytes
    //   of earlier samples of this service); never memory Rust left uninitialised.
    // - Every bit pattern is a valid `T`: `Item` is sealed to `Point`, `ClusterBox`,
    //   `FramePose` and `ImuSample`, structs of integers and floats only (and arrays of
    //   them), without bools, enums, references or niches (`frames.rs`, with a test).
    // - Readers see only the places the stage wrote: the header's `point_count`, set
    //   at send, bounds every read (`ItemFrame::points`).
    unsafe { sample.assume_init() }
}
