// The per-frame buffers of the forward warp, recycled across frames (a pool for callers that keep
// none), and the output planes they hand out.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "core/camera.h"
#include "core/frame.h"

namespace relight {

// Per-frame buffers of the forward warp (the ray cast takes the argument but uses none), reused
// across frames so that a frame
// allocates (and page-faults) nothing. A workspace serves one render at a time; its contents
// between renders are unspecified. Renders given no workspace borrow one from a process-wide pool
// that keeps at most kWorkspacePoolSize idle workspaces (thread-safe).
struct ViewWorkspace {
  // One source's sample at one desired pixel.
  struct LayerSample {
    float depth;     // z in the desired view; +inf: nothing landed
    int32_t source;  // reference pixel index, -1: nothing landed
  };
  // A reference pixel after the warping equation.
  struct WarpedPoint {
    float x, y;   // desired image position (pixels)
    float delta;  // disparity in the desired view, 1 / z2; 0: dropped (x, y, z unspecified)
    float z;      // float(1.0 / double(delta)): the point splat's depth
  };
  // Per source its layer (per desired pixel, row-major); per splat task (a source's band of
  // desired rows, core/splat.h) the two warped reference rows it reads at a time (row v in
  // rows[(v & 1) * W ...]) and their back-face flags.
  std::vector<std::vector<LayerSample>> layers;
  std::vector<std::vector<WarpedPoint>> warped_rows;
  std::vector<std::vector<uint8_t>> culled_rows;
  // The last output planes handed out; reused by the next render when the caller has released
  // every plane (cv::Mat reference count 1), else replaced by fresh ones.
  Frame recycled;
};
inline constexpr size_t kWorkspacePoolSize = 4;

// The caller's workspace when given, else one borrowed from the pool for the lease's lifetime.
class WorkspaceLease {
 public:
  explicit WorkspaceLease(ViewWorkspace* given);
  ~WorkspaceLease();
  WorkspaceLease(const WorkspaceLease&) = delete;
  WorkspaceLease& operator=(const WorkspaceLease&) = delete;
  ViewWorkspace& get() { return given_ != nullptr ? *given_ : *owned_; }

 private:
  ViewWorkspace* given_;
  std::unique_ptr<ViewWorkspace> owned_;
};

// A frame of the desired camera's size whose planes have unspecified contents (the caller writes
// every pixel): ws.recycled's planes when the previous frame's owner has released them all, else
// fresh ones (then remembered in ws.recycled).
Frame AcquireFrame(const Camera& desired, ViewWorkspace& ws);

}  // namespace relight
