// server/scene_store: an upload's preprocessing does not hold the scene's mutation lock.
#include "server/scene_store.h"

#include <gtest/gtest.h>

#include <chrono>
#include <future>
#include <string>
#include <vector>

#include "tests/server/png_upload.h"

namespace relight::server {
namespace {

// A light is created on the scene from inside the upload's first progress report (the
// segmentation stage). Before, CommitUpload took the mutation lock before preprocessing, so the
// edit waited for the whole upload (here: the 10 s wait below ran out, then both finished). Now it
// completes while the upload waits, and the upload, committed after it, traces that light too.
TEST(SceneStoreTest, LightEditsGoOnWhileAnUploadPreprocesses) {
  SceneStore store(Limits{}, SceneOptions{}, DataDir(""));
  ASSERT_TRUE(store.CreateScene("s", "S").ok());

  testing::PngUpload u = testing::MakePngUpload(cv::Mat1w(48, 64, uint16_t{2000}));  // depth 2
  const v1::UploadHeader& h = u.header;
  const std::string& bytes = u.bytes;
  const UploadPlan* plan = &u.plan;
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

// An upload beyond --max-memory-mb is refused before any preprocessing (no progress is reported)
// and leaves its id free.
TEST(SceneStoreTest, UploadOverTheMemoryLimitIsRefusedBeforePreprocessing) {
  Limits limits;
  limits.max_memory_mb = 1;
  SceneStore store(limits, SceneOptions{}, DataDir(""));
  ASSERT_TRUE(store.CreateScene("s", "S").ok());
  ASSERT_GT(EstimateReferenceBytes(512, 512), int64_t{1024} * 1024);
  testing::PngUpload u = testing::MakePngUpload(cv::Mat1w(512, 512, uint16_t{2000}));
  StatusOr<SceneStore::Reservation> reservation = store.ReserveUpload(u.plan, u.header);
  ASSERT_TRUE(reservation.ok()) << reservation.status();
  int reports = 0;
  StatusOr<v1::Reference> ref = store.CommitUpload(*reservation, u.plan, u.header, u.bytes,
                                                   [&](PreprocessStage, double) { ++reports; });
  EXPECT_EQ(ref.status().code(), absl::StatusCode::kResourceExhausted) << ref.status();
  EXPECT_NE(ref.status().message().find("--max-memory-mb"), std::string::npos);
  EXPECT_EQ(reports, 0);
  EXPECT_TRUE(store.ReserveUpload(u.plan, u.header).ok());  // released
}

// Observers subscribed before AnnounceStopping hear KIND_SERVER_STOPPING; a subscription after it
// is refused UNAVAILABLE, so no stream waits for an announcement it missed.
TEST(SceneStoreTest, SubscriptionsAfterTheStopAnnouncementAreRefused) {
  struct Recorder : SceneObserver {
    std::vector<v1::SceneEvent::Kind> kinds;
    void OnSceneEvent(const v1::SceneEvent& e) override { kinds.push_back(e.kind()); }
  };
  SceneStore store(Limits{}, SceneOptions{}, DataDir(""));
  ASSERT_TRUE(store.CreateScene("s", "S").ok());
  StatusOr<std::shared_ptr<SceneEntry>> entry = store.Find("s");
  ASSERT_TRUE(entry.ok());
  auto early = std::make_shared<Recorder>(), late = std::make_shared<Recorder>();
  ASSERT_TRUE(store.Subscribe(**entry, early).ok());
  store.AnnounceStopping();
  EXPECT_EQ(early->kinds, std::vector<v1::SceneEvent::Kind>{v1::SceneEvent::KIND_SERVER_STOPPING});
  EXPECT_EQ(store.Subscribe(**entry, late).code(), absl::StatusCode::kUnavailable);
}

}  // namespace
}  // namespace relight::server
