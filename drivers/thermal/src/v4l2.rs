//! V4L2 Y16 thermal cameras (FLIR Lepton on PureThermal, Boson) with the
//! v4l crate. The unit is per device: centi-kelvin (Lepton TLinear) or raw
//! counts (not radiometric: flagged so that flashover logic never trusts
//! its absolute values).

use std::path::Path;

use v4l::buffer::Type;
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, FourCC};

use crate::frame::{PixelUnit, ThermalFrame};
use crate::y16::destride;

/// `Y16 `: 16-bit little-endian grey.
pub const Y16: [u8; 4] = *b"Y16 ";

/// An open, streaming V4L2 camera.
pub struct V4l2Camera {
    stream: Stream<'static>,
    width: u32,
    height: u32,
    stride: usize,
    big_endian: bool,
    unit: PixelUnit,
    id: String,
    scratch: Vec<u8>,
}

impl V4l2Camera {
    /// Opens `path`, asks for Y16 at `width`×`height`, and starts
    /// streaming with four mmap buffers.
    pub fn open(
        path: &Path,
        width: u32,
        height: u32,
        unit: PixelUnit,
    ) -> std::io::Result<V4l2Camera> {
        let dev = Device::with_path(path)?;
        let mut fmt = dev.format()?;
        fmt.width = width;
        fmt.height = height;
        fmt.fourcc = FourCC::new(&Y16);
        // Reset stride and size: set_format would otherwise carry the
        // previous format's values and some drivers keep the larger stride.
        fmt.stride = 0;
        fmt.size = 0;
        let got = dev.set_format(&fmt)?;
        let le = FourCC::new(&Y16);
        let be = FourCC::from(u32::from_le_bytes(Y16) | 0x8000_0000);
        if got.fourcc != le && got.fourcc != be {
            return Err(std::io::Error::other(format!(
                "{} does not offer Y16 (got {})",
                path.display(),
                got.fourcc
            )));
        }
        // The stream borrows the device for its lifetime; the camera owns
        // both for the life of the process, so leak the device handle.
        let dev: &'static Device = Box::leak(Box::new(dev));
        let stream = Stream::with_buffers(dev, Type::VideoCapture, 4)?;
        Ok(V4l2Camera {
            stream,
            width: got.width,
            height: got.height,
            stride: got.stride as usize,
            big_endian: got.fourcc == be,
            unit,
            id: path.display().to_string(),
            scratch: Vec::new(),
        })
    }

    /// The next frame (blocking).
    pub fn next_frame(&mut self) -> std::io::Result<ThermalFrame> {
        let (buf, meta) = self.stream.next()?;
        if !destride(
            buf,
            self.width as usize,
            self.height as usize,
            self.stride,
            self.big_endian,
            &mut self.scratch,
        ) {
            return Err(std::io::Error::other("short V4L2 buffer"));
        }
        let mut f = ThermalFrame::from_le_u16(self.width, self.height, &self.scratch, self.unit);
        f.frame_id = meta.sequence as u64;
        f.camera_id = self.id.clone();
        Ok(f)
    }
}
