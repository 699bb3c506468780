#include "core/view_workspace.h"

#include <mutex>
#include <utility>

namespace relight {
namespace {

std::mutex& PoolMutex() {
  static std::mutex m;
  return m;
}
std::vector<std::unique_ptr<ViewWorkspace>>& Pool() {
  static std::vector<std::unique_ptr<ViewWorkspace>> pool;
  return pool;
}

// A plane of the frame is reusable when only the workspace still refers to it.
bool Released(const cv::Mat& m, int rows, int cols, int type) {
  if (m.u == nullptr || m.rows != rows || m.cols != cols || m.type() != type) return false;
  return __atomic_load_n(&m.u->refcount, __ATOMIC_ACQUIRE) == 1;
}

}  // namespace

WorkspaceLease::WorkspaceLease(ViewWorkspace* given) : given_(given) {
  if (given_ != nullptr) return;
  {
    std::lock_guard<std::mutex> lock(PoolMutex());
    auto& pool = Pool();
    if (!pool.empty()) {
      owned_ = std::move(pool.back());
      pool.pop_back();
    }
  }
  if (!owned_) owned_ = std::make_unique<ViewWorkspace>();
}

WorkspaceLease::~WorkspaceLease() {
  if (!owned_) return;
  std::lock_guard<std::mutex> lock(PoolMutex());
  auto& pool = Pool();
  if (pool.size() < kWorkspacePoolSize) pool.push_back(std::move(owned_));
}

Frame AcquireFrame(const Camera& desired, ViewWorkspace& ws) {
  const int dw = desired.width(), dh = desired.height();
  Frame& r = ws.recycled;
  const bool reuse = Released(r.rgb, dh, dw, CV_32FC3) && Released(r.valid, dh, dw, CV_8UC1) &&
                     Released(r.depth, dh, dw, CV_32FC1) &&
                     Released(r.source_reference, dh, dw, CV_32SC1) &&
                     Released(r.source_pixel, dh, dw, CV_32SC1);
  if (!reuse) {
    r = Frame{};  // drops the workspace's references; the caller keeps its frame
    r.rgb.create(dh, dw);
    r.valid.create(dh, dw);
    r.depth.create(dh, dw);
    r.source_reference.create(dh, dw);
    r.source_pixel.create(dh, dw);
  }
  Frame frame;
  frame.camera = desired;
  frame.rgb = r.rgb;  // shallow: the planes are shared until the caller releases them
  frame.valid = r.valid;
  frame.depth = r.depth;
  frame.source_reference = r.source_reference;
  frame.source_pixel = r.source_pixel;
  return frame;
}

}  // namespace relight
