// server/scene_store: an upload's preprocessing does not hold the scene's mutation lock.
#include "server/scene_store.h"

#include <gtest/gtest.h>

#include <chrono>
#include <future>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "server/convert.h"
#include "server/validation.h"

namespace relight::server {
namespace {

std::string Encode(const cv::Mat& image) {
  std::vector<uchar> bytes;
  EXPECT_TRUE(cv::imencode(".png", image, bytes));
  return std::string(bytes.begin(), bytes.end());
}

// A light is created on the scene from inside the upload's first progress report (the
// segmentation stage). Before, CommitUpload took the mutation lock before preprocessing, so the
// edit waited for the whole upload (here: the 10 s wait below ran out, then both finished). Now it
// completes while the upload waits, and the upload, committed after it, traces that light too.
TEST(SceneStoreTest, LightEditsGoOnWhileAnUploadPreprocesses) {
  SceneStore store(Limits{}, SceneOptions{}, DataDir(""));
  ASSERT_TRUE(store.CreateScene("s", "S").ok());

  // A 64 x 48 PNG upload: a plane at depth 2 (16-bit depth in millimetres).
  const std::string colour = Encode(cv::Mat3b(48, 64, cv::Vec3b(90, 120, 150)));
  const std::string bytes = colour + Encode(cv::Mat1w(48, 64, uint16_t{2000}));
  v1::UploadHeader h;
  h.set_parent("scenes/s");
  h.set_reference_id("r");
  h.set_size_bytes(static_cast<int64_t>(bytes.size()));
  h.set_checksum_kind(v1::CHECKSUM_KIND_CRC32C);
  h.set_checksum("abcd");  // not checked by CommitUpload (the stream checks it)
  h.set_depth_kind(v1::DEPTH_KIND_Z);
  StatusOr<Camera> cam = Camera::LookAt(64, 48, 60, {0, 0, 0}, {0, 0, 1}, {0, -1, 0});
  ASSERT_TRUE(cam.ok());
  *h.mutable_camera() = CameraToProto(*cam);
  h.set_format(v1::REFERENCE_FORMAT_PNG_DEPTH16);
  h.set_colour_size_bytes(static_cast<int64_t>(colour.size()));
  StatusOr<UploadPlan> plan = ValidateUploadHeader(h, Limits{});
  ASSERT_TRUE(plan.ok()) << plan.status();
  StatusOr<SceneStore::Reservation> reservation = store.ReserveUpload(*plan, h);
  ASSERT_TRUE(reservation.ok()) << reservation.status();

  LightEditPlan light;
  light.scene = "s";
  light.light_id = "lamp";
  light.light.kind = LightKind::kPoint;
  light.light.position = {0.0, -1.0, 0.5};
  light.light.intensity = Eigen::Vector3f::Constant(4.0f);
  std::future<StatusOr<v1::LightChange>> edit;
  bool edit_done_during_upload = false;
  auto progress = [&](PreprocessStage stage, double) {
    if (stage != PreprocessStage::kSegment || edit.valid()) return;
    edit = std::async(std::launch::async, [&] { return store.CreateLight(light); });
    edit_done_during_upload = edit.wait_for(std::chrono::seconds(10)) == std::future_status::ready;
  };
  StatusOr<v1::Reference> ref = store.CommitUpload(*reservation, *plan, h, bytes, progress);
  ASSERT_TRUE(ref.ok()) << ref.status();
  ASSERT_TRUE(edit.valid()) << "no segmentation progress was reported";
  const StatusOr<v1::LightChange> created = edit.get();
  ASSERT_TRUE(created.ok()) << created.status();
  EXPECT_TRUE(edit_done_during_upload) << "the light edit waited for the upload's preprocessing";

  // The upload committed after the light existed: the new reference has that light's mask.
  StatusOr<std::shared_ptr<SceneEntry>> entry = store.Find("s");
  ASSERT_TRUE(entry.ok());
  StatusOr<cv::Mat1f> mask = (*entry)->scene->VisibilityMask("r", "lamp");
  ASSERT_TRUE(mask.ok()) << mask.status();
  EXPECT_EQ(mask->rows, 48);
  EXPECT_GT(cv::countNonZero(*mask), 0);  // the light faces the plane: some pixels are lit
}

}  // namespace
}  // namespace relight::server
