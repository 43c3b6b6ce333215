//! Pixels without tensors: the JPEG decoder ([`jpeg`], libjpeg-turbo's output byte for byte),
//! Pillow's resampling and torchvision's crop ([`resize`]). Builds in seconds without libtorch;
//! `aigen-model` turns the pixels into network inputs.

pub mod jpeg;
pub mod resize;
