// server/scene_store: the mutation lock (uploads preprocess outside it, refinements never wait in
// line for it), the stop announcement, and light changes that cannot be saved.
#include "server/scene_store.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <functional>
#include <future>
#include <mutex>
#include <string>
#include <thread>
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

// A refinement task of an outdated edit ends without asking again, even while the scene's
// mutation lock is taken: before, every edit made while the scene was busy left a chain of tasks
// asking every refine delay until the lock came free. The current edit's task still asks again,
// and refines once the lock is free.
TEST(SceneStoreTest, OutdatedRefinementsAreDroppedWhileTheSceneIsBusy) {
  SceneStore store(Limits{}, SceneOptions{}, DataDir(""));
  std::vector<std::function<void()>> tasks;  // the scheduler's queue, run by hand
  store.SetRefinementScheduler(
      [&](std::chrono::milliseconds, std::function<void()> task) { tasks.push_back(task); },
      std::chrono::milliseconds(300));
  ASSERT_TRUE(store.CreateScene("s", "S").ok());
  // A wall 2 m away with a box 1 m away in front of its middle: the box's shadow has a penumbra.
  cv::Mat1w depth(48, 64, uint16_t{2000});
  depth(cv::Rect(24, 16, 16, 16)).setTo(1000);
  testing::PngUpload u = testing::MakePngUpload(depth);
  StatusOr<SceneStore::Reservation> reservation = store.ReserveUpload(u.plan, u.header);
  ASSERT_TRUE(reservation.ok()) << reservation.status();
  ASSERT_TRUE(store.CommitUpload(*reservation, u.plan, u.header, u.bytes, {}).ok());

  LightEditPlan light;
  light.scene = "s";
  light.light_id = "soft";
  light.light.kind = LightKind::kArea;
  light.light.shape = AreaShape::kSphere;
  light.light.position = {0.6, -0.4, 0.2};
  light.light.radius = 0.15;
  light.light.samples = 64;
  light.light.intensity = Eigen::Vector3f::Constant(4.0f);
  light.budget.error_target = 0.3;
  StatusOr<v1::LightChange> created = store.CreateLight(light);
  ASSERT_TRUE(created.ok()) << created.status();
  ASSERT_GT(created->stats().error_estimate(), 0.0) << "the coarse pass was exact";
  ASSERT_EQ(tasks.size(), 1u);
  light.light.position.x() = 0.5;  // moved: a second approximate edit
  StatusOr<v1::LightChange> moved = store.UpdateLight(light);
  ASSERT_TRUE(moved.ok()) << moved.status();
  ASSERT_GT(moved->stats().error_estimate(), 0.0);
  ASSERT_EQ(tasks.size(), 2u);

  StatusOr<std::shared_ptr<SceneEntry>> entry = store.Find("s");
  ASSERT_TRUE(entry.ok());
  struct Recorder : SceneObserver {
    int refined = 0;
    void OnSceneEvent(const v1::SceneEvent& e) override {
      refined += e.kind() == v1::SceneEvent::KIND_LIGHT_UPDATED;
    }
  };
  auto recorder = std::make_shared<Recorder>();
  ASSERT_TRUE(store.Subscribe(**entry, recorder).ok());
  {
    // Another mutation runs: the lock is held by another thread (try_lock on a mutex the calling
    // thread holds is undefined).
    std::promise<void> held, release;
    std::thread busy([&] {
      std::lock_guard<std::mutex> lock((*entry)->mutation_mu);
      held.set_value();
      release.get_future().wait();
    });
    held.get_future().wait();
    std::vector<std::function<void()>> run;
    run.swap(tasks);
    run[0]();  // the creation's task: outdated, ends
    EXPECT_EQ(tasks.size(), 0u) << "an outdated refinement asked again";
    run[1]();  // the move's task: current, the lock is taken: asks again
    EXPECT_EQ(tasks.size(), 1u);
    release.set_value();
    busy.join();
  }
  std::vector<std::function<void()>> run;
  run.swap(tasks);
  EXPECT_EQ(recorder->refined, 0);
  run[0]();  // the lock is free: retraces exactly and tells the observers
  EXPECT_TRUE(tasks.empty());
  EXPECT_EQ(recorder->refined, 1);
  EXPECT_EQ(store.refinements_preempted.load(), 0);
}

// A light change that cannot be saved (lights.pb cannot be replaced) stands in memory: its event
// goes out and the caller hears INTERNAL saying the change is applied but not saved (before, the
// observers heard nothing of a light that was live).
TEST(SceneStoreTest, ALightChangeThatCannotBeSavedIsAnnouncedAndSaysSo) {
  namespace fs = std::filesystem;
  const fs::path root = fs::temp_directory_path() / ("persist_fail_" + std::to_string(getpid()));
  fs::remove_all(root);
  SceneStore store(Limits{}, SceneOptions{}, DataDir(root.string()));
  ASSERT_TRUE(store.Load().ok());
  ASSERT_TRUE(store.CreateScene("s", "S").ok());
  LightEditPlan light;
  light.scene = "s";
  light.light_id = "key";
  light.light.kind = LightKind::kPoint;
  light.light.position = {0.0, -1.0, 0.5};
  ASSERT_TRUE(store.CreateLight(light).ok());
  // lights.pb becomes a non-empty directory: the atomic rename onto it fails (also for root).
  fs::path lights_pb;
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.path().filename() == "lights.pb") lights_pb = e.path();
  ASSERT_FALSE(lights_pb.empty());
  fs::remove(lights_pb);
  fs::create_directories(lights_pb / "blocker");
  StatusOr<std::shared_ptr<SceneEntry>> entry = store.Find("s");
  ASSERT_TRUE(entry.ok());
  struct Recorder : SceneObserver {
    std::vector<v1::SceneEvent::Kind> kinds;
    void OnSceneEvent(const v1::SceneEvent& e) override { kinds.push_back(e.kind()); }
  };
  auto recorder = std::make_shared<Recorder>();
  ASSERT_TRUE(store.Subscribe(**entry, recorder).ok());
  light.light.position.x() = 0.5;
  StatusOr<v1::LightChange> moved = store.UpdateLight(light);
  EXPECT_EQ(moved.status().code(), absl::StatusCode::kInternal) << moved.status();
  EXPECT_NE(moved.status().message().find("applied but could not be saved"), std::string::npos)
      << moved.status();
  EXPECT_EQ(recorder->kinds, std::vector<v1::SceneEvent::Kind>{v1::SceneEvent::KIND_LIGHT_UPDATED});
  EXPECT_EQ((*entry)->scene->Lights().at("key").position.x(), 0.5);  // the change stands
  fs::remove_all(root);
}

// The store's scenes validate references with its --max-image-pixels (uploads decode with the
// same limit; a scene with the core's default refused what the server had accepted, or took what
// it should refuse).
TEST(SceneStoreTest, ScenesTakeTheStoresPixelLimit) {
  Limits limits;
  limits.max_image_pixels = 1000;
  SceneStore store(limits, SceneOptions{}, DataDir(""));
  ASSERT_TRUE(store.CreateScene("s", "S").ok());
  testing::PngUpload u = testing::MakePngUpload(cv::Mat1w(32, 32, uint16_t{2000}));  // 1024 px
  StatusOr<SceneStore::Reservation> reservation = store.ReserveUpload(u.plan, u.header);
  ASSERT_TRUE(reservation.ok()) << reservation.status();
  StatusOr<v1::Reference> ref = store.CommitUpload(*reservation, u.plan, u.header, u.bytes, {});
  EXPECT_EQ(ref.status().code(), absl::StatusCode::kResourceExhausted) << ref.status();
  EXPECT_NE(ref.status().message().find("1000"), std::string::npos) << ref.status();
}

// A reference whose files cannot be deleted stays, in memory and on disk: the files go only once
// the scene's new state is complete, and a failure there publishes nothing (before, the files went
// first and a later failure left a reference in memory that a restart would lose).
TEST(SceneStoreTest, AReferenceWhoseFilesCannotBeDeletedStays) {
  namespace fs = std::filesystem;
  const fs::path root = fs::temp_directory_path() / ("delete_fail_" + std::to_string(getpid()));
  fs::remove_all(root);
  SceneStore store(Limits{}, SceneOptions{}, DataDir(root.string()));
  ASSERT_TRUE(store.Load().ok());
  ASSERT_TRUE(store.CreateScene("s", "S").ok());
  testing::PngUpload u = testing::MakePngUpload(cv::Mat1w(32, 32, uint16_t{2000}));
  StatusOr<SceneStore::Reservation> reservation = store.ReserveUpload(u.plan, u.header);
  ASSERT_TRUE(reservation.ok()) << reservation.status();
  ASSERT_TRUE(store.CommitUpload(*reservation, u.plan, u.header, u.bytes, {}).ok());
  testing::PngUpload u2 = testing::MakePngUpload(cv::Mat1w(32, 32, uint16_t{1500}));
  u2.header.set_reference_id("r2");  // a second reference: removing r retraces r2's masks
  u2.Revalidate();
  StatusOr<SceneStore::Reservation> reservation2 = store.ReserveUpload(u2.plan, u2.header);
  ASSERT_TRUE(reservation2.ok()) << reservation2.status();
  ASSERT_TRUE(store.CommitUpload(*reservation2, u2.plan, u2.header, u2.bytes, {}).ok());
  LightEditPlan light;  // a light: the removal retraces, and can be cancelled there
  light.scene = "s";
  light.light_id = "key";
  light.light.kind = LightKind::kPoint;
  light.light.position = {0.0, -1.0, 0.5};
  ASSERT_TRUE(store.CreateLight(light).ok());
  fs::path ref_pb;
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.path().filename() == "r.pb") ref_pb = e.path();
  ASSERT_FALSE(ref_pb.empty());
  ReferenceId id;
  id.scene = "s";
  id.reference = "r";
  // Cancelled during the retrace: the files are still there (they used to go first).
  const std::atomic<bool> cancelled{true};
  EXPECT_EQ(store.DeleteReference(id, &cancelled).code(), absl::StatusCode::kCancelled);
  EXPECT_TRUE(fs::exists(ref_pb));
  EXPECT_TRUE(fs::exists(fs::path(ref_pb).replace_extension(".bytes")));
  // r.pb becomes a non-empty directory: removing it fails (also for root).
  fs::remove(ref_pb);
  fs::create_directories(ref_pb / "blocker");
  EXPECT_EQ(store.DeleteReference(id).code(), absl::StatusCode::kInternal);
  StatusOr<std::vector<v1::Reference>> refs = store.ListReferences("s");
  ASSERT_TRUE(refs.ok());
  EXPECT_EQ(refs->size(), 2u);
  StatusOr<std::shared_ptr<SceneEntry>> entry = store.Find("s");
  ASSERT_TRUE(entry.ok());
  EXPECT_EQ((*entry)->scene->References().size(), 2u);
  fs::remove_all(ref_pb);  // unblocked: the deletion goes through
  EXPECT_TRUE(store.DeleteReference(id).ok());
  EXPECT_EQ((*entry)->scene->References().size(), 1u);
  fs::remove_all(root);
}

}  // namespace
}  // namespace relight::server
