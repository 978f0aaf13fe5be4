//! One frame sequence per view, put together into a [`FrameSource`] whose
//! views agree on frame count and size.

use std::borrow::Cow;

use super::{FrameError, FrameSource};

/// The frames of one view (a folder of images, a video file).
pub trait ViewFrames: Send + Sync {
    /// Frames in the sequence.
    fn frames(&self) -> usize;
    /// (height, width) in pixels.
    fn size(&self) -> (usize, usize);
    /// What the sequence is read from (a folder or file), for messages.
    fn origin(&self) -> String;
    /// Writes frame `t` as `[H][W][3]` RGB bytes into `out`.
    fn read(&self, t: usize, out: &mut [u8]) -> Result<(), FrameError>;
    /// The frames' file names in order (frame folders; empty for a video
    /// file), for matching camera files that name images.
    fn frame_names(&self) -> Vec<String> {
        Vec::new()
    }
}

/// Views, each a named [`ViewFrames`], checked to agree.
pub struct MultiView {
    names: Vec<String>,
    views: Vec<Box<dyn ViewFrames>>,
    frames: usize,
    height: usize,
    width: usize,
}

impl MultiView {
    /// Puts named views together. Errors name the first view whose frame
    /// count or size differs from the first view's, and reject no views,
    /// empty views and repeated names.
    pub fn new(views: Vec<(String, Box<dyn ViewFrames>)>) -> Result<Self, FrameError> {
        let Some((first_name, first)) = views.first() else {
            return Err(FrameError::Layout("no views to read".into()));
        };
        let (frames, (height, width)) = (first.frames(), first.size());
        for (name, v) in &views {
            if v.frames() == 0 {
                return Err(FrameError::Layout(format!(
                    "view {name} ({}) has no frames",
                    v.origin()
                )));
            }
            if v.frames() != frames {
                return Err(FrameError::Layout(format!(
                    "view {name} ({}) has {} frames, view {first_name} has {frames}: every view needs the same frame count",
                    v.origin(),
                    v.frames()
                )));
            }
            if v.size() != (height, width) {
                let (h, w) = v.size();
                return Err(FrameError::Layout(format!(
                    "view {name} ({}) has {w}x{h} frames, view {first_name} has {width}x{height}: every view needs the same frame size",
                    v.origin()
                )));
            }
        }
        for (i, (name, _)) in views.iter().enumerate() {
            if views[..i].iter().any(|(n, _)| n == name) {
                return Err(FrameError::Layout(format!("view {name} is given twice")));
            }
        }
        let (names, views) = views.into_iter().unzip();
        Ok(Self {
            names,
            views,
            frames,
            height,
            width,
        })
    }

    /// The view names, in view order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The frame file names of `view` ([`ViewFrames::frame_names`]).
    pub fn frame_names(&self, view: usize) -> Vec<String> {
        self.views
            .get(view)
            .map_or_else(Vec::new, |v| v.frame_names())
    }
}

impl FrameSource for MultiView {
    fn views(&self) -> usize {
        self.views.len()
    }
    fn frames(&self) -> usize {
        self.frames
    }
    fn height(&self) -> usize {
        self.height
    }
    fn width(&self) -> usize {
        self.width
    }
    fn view_name(&self, view: usize) -> Cow<'_, str> {
        Cow::Borrowed(&self.names[view])
    }
    fn read_frame(&self, view: usize, t: usize, out: &mut [u8]) -> Result<(), FrameError> {
        let v = self.views.get(view).ok_or_else(|| {
            FrameError::Layout(format!(
                "view {view} does not exist ({} views)",
                self.views.len()
            ))
        })?;
        if t >= self.frames {
            return Err(FrameError::Layout(format!(
                "frame {t} of view {} does not exist ({} frames)",
                self.names[view], self.frames
            )));
        }
        if out.len() != self.height * self.width * 3 {
            return Err(FrameError::Layout(format!(
                "frame buffer has {} bytes, a frame of view {} has {}",
                out.len(),
                self.names[view],
                self.height * self.width * 3
            )));
        }
        v.read(t, out)
    }
}
