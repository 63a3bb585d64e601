#include "erlvlm/reward/dataset.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "../core/hostile_input.h"
#include "erlvlm/core/image.h"
#include "test_util.h"

namespace erlvlm::reward {
namespace {
using erlvlm::testing::expect_error;
using erlvlm::testing::scratch_dir;

std::string make_dataset(const std::string& name, const std::string& jsonl,
                         const std::string& yaml = "num_ratings: 3\nrating_labels: [Bad, Average, Good]\n"
                                                   "task_description: open the drawer\n") {
  auto dir = scratch_dir(name);
  std::filesystem::create_directories(dir + "/images");
  for (int i = 0; i < 3; ++i) {
    Image img(8, 6);
    img.at(i, 0)[0] = 255;
    save_png(dir + "/images/" + std::to_string(i) + ".png", img);
  }
  std::ofstream(dir + "/ratings.jsonl") << jsonl;
  if (!yaml.empty()) std::ofstream(dir + "/dataset.yaml") << yaml;
  return dir;
}

TEST(RatingDataset, ParsesEntriesAndInfo) {
  auto dir = make_dataset("ds_ok",
                          "{\"frames\": [\"images/0.png\"], \"rating\": 0, \"teacher\": \"gemini\", \"text\": \"far\"}\n"
                          "\n"
                          "{\"frames\": [\"images/1.png\"], \"rating\": 2}\n"
                          "{\"frames\": [\"images/2.png\"], \"rating\": 2, \"actions\": [\"move\"]}\n");
  auto data = load_rating_dataset(dir);
  EXPECT_EQ(data.info.num_ratings, 3);
  EXPECT_EQ(data.info.rating_labels[2], "Good");
  EXPECT_EQ(data.info.task_description, "open the drawer");
  ASSERT_EQ(data.entries.size(), 3u);
  EXPECT_EQ(data.entries[0].teacher, "gemini");
  EXPECT_EQ(data.entries[1].line, 3);
  EXPECT_EQ(data.class_counts(), (std::vector<int64_t>{1, 0, 2}));
  auto frames = load_frames(data, 4);
  EXPECT_EQ(frames.sizes(), (std::vector<int64_t>{3, 1, 3, 4, 4}));
}

TEST(RatingDataset, RatingOutsideTheScaleNamesTheLine) {
  auto dir = make_dataset("ds_range",
                          "{\"frames\": [\"images/0.png\"], \"rating\": 0}\n"
                          "{\"frames\": [\"images/1.png\"], \"rating\": 3}\n");
  expect_error([&] { load_rating_dataset(dir); }, {"ratings.jsonl:2", "rating 3 outside 0..2"});
  auto neg = make_dataset("ds_neg", "{\"frames\": [\"images/0.png\"], \"rating\": -1}\n");
  expect_error([&] { load_rating_dataset(neg); }, {"ratings.jsonl:1", "outside"});
}

TEST(RatingDataset, MalformedLinesNameTheLine) {
  auto dir = make_dataset("ds_json", "{\"frames\": [\"images/0.png\"], \"rating\": 0}\n{\"frames\": [\n");
  expect_error([&] { load_rating_dataset(dir); }, {"ratings.jsonl:2", "malformed JSON"});
  auto nofr = make_dataset("ds_noframes", "{\"rating\": 1}\n");
  expect_error([&] { load_rating_dataset(nofr); }, {"ratings.jsonl:1", "frames"});
  auto str = make_dataset("ds_strrating", "{\"frames\": [\"images/0.png\"], \"rating\": \"good\"}\n");
  expect_error([&] { load_rating_dataset(str); }, {"ratings.jsonl:1", "rating"});
  auto uneq = make_dataset("ds_unequal",
                           "{\"frames\": [\"images/0.png\"], \"rating\": 0}\n"
                           "{\"frames\": [\"images/0.png\", \"images/1.png\"], \"rating\": 1}\n");
  expect_error([&] { load_rating_dataset(uneq); }, {"ratings.jsonl:2", "2 steps"});
}

TEST(RatingDataset, EmptyOrSingleClassDatasetsAreRefused) {
  auto empty = make_dataset("ds_empty", "\n");
  expect_error([&] { load_rating_dataset(empty); }, {"empty"});
  auto one = make_dataset("ds_oneclass",
                          "{\"frames\": [\"images/0.png\"], \"rating\": 1}\n"
                          "{\"frames\": [\"images/1.png\"], \"rating\": 1}\n");
  expect_error([&] { load_rating_dataset(one); }, {"same rating", "two classes"});
}

TEST(RatingDataset, MissingOrBadInfoFile) {
  auto noyaml = make_dataset("ds_noyaml", "{\"frames\": [\"images/0.png\"], \"rating\": 0}\n", "");
  expect_error([&] { load_rating_dataset(noyaml); }, {"dataset.yaml", "not found"});
  auto mismatch = make_dataset("ds_labels", "{\"frames\": [\"images/0.png\"], \"rating\": 0}\n",
                               "num_ratings: 2\nrating_labels: [Bad, Average, Good]\n");
  expect_error([&] { load_rating_dataset(mismatch); }, {"dataset.yaml", "3 labels", "num_ratings is 2"});
  expect_error([] { load_rating_dataset("/nonexistent/ds"); }, {"/nonexistent/ds"});
}

TEST(RatingDataset, MissingOrUnreadableImagesNameFileAndLine) {
  auto dir = make_dataset("ds_missing",
                          "{\"frames\": [\"images/0.png\"], \"rating\": 0}\n"
                          "{\"frames\": [\"images/nothere.png\"], \"rating\": 1}\n");
  auto data = load_rating_dataset(dir);
  expect_error([&] { load_frames(data, 8); }, {"nothere.png", "line 2"});
  auto bad = make_dataset("ds_badpng",
                          "{\"frames\": [\"images/0.png\"], \"rating\": 0}\n"
                          "{\"frames\": [\"images/broken.png\"], \"rating\": 1}\n");
  std::ofstream(bad + "/images/broken.png") << "\x89PNG but not really";
  auto bad_data = load_rating_dataset(bad);
  expect_error([&] { load_frames(bad_data, 8); }, {"broken.png", "cannot decode", "line 2"});
}

TEST(RatingDataset, StateActionInputs) {
  auto dir = make_dataset("ds_inputs",
                          "{\"inputs\": [[0.1, 0.2, 0.3]], \"rating\": 0}\n"
                          "{\"inputs\": [[0.4, 0.5, 0.6]], \"rating\": 1}\n");
  auto data = load_rating_dataset(dir);
  auto x = load_inputs(data);
  EXPECT_EQ(x.sizes(), (std::vector<int64_t>{2, 1, 3}));
  EXPECT_NEAR(x[1][0][2].item<double>(), 0.6, 1e-6);
}

using erlvlm::hostile::expect_error_quickly;

const std::string kFirst = "{\"frames\": [\"images/0.png\"], \"rating\": 0}\n";

TEST(RatingDataset, FramePathNamingADirectoryIsAnErrorAtAnyThreadCount) {
  auto dir = make_dataset("ds_dirframe", kFirst + "{\"frames\": [\"images\"], \"rating\": 1}\n");
  auto data = load_rating_dataset(dir);
  for (int threads : {1, 2, 4})
    expect_error_quickly([&] { load_frames(data, 4, threads); },
                         {dir + "/images: image file is a directory", "line 2"});
  auto dot = make_dataset("ds_dotframe", kFirst + "{\"frames\": [\"./\"], \"rating\": 1}\n");
  auto dot_data = load_rating_dataset(dot);
  expect_error_quickly([&] { load_frames(dot_data, 4, 2); }, {"directory", "line 2"});
  auto empty = make_dataset("ds_emptyframe", kFirst + "{\"frames\": [\"\"], \"rating\": 1}\n");
  expect_error_quickly([&] { load_rating_dataset(empty); }, {"ratings.jsonl:2", "frame path '' is empty"});
}

TEST(RatingDataset, NonRegularDatasetFilesAreRefusedWithoutBlocking) {
  auto yaml_dir = make_dataset("ds_yamldir", kFirst, "");
  std::filesystem::create_directories(yaml_dir + "/dataset.yaml");
  expect_error_quickly([&] { load_rating_dataset(yaml_dir); }, {"dataset.yaml", "directory"});
  auto yaml_fifo = make_dataset("ds_yamlfifo", kFirst, "");
  hostile::make_fifo(yaml_fifo + "/dataset.yaml");
  expect_error_quickly([&] { load_rating_dataset(yaml_fifo); }, {"dataset.yaml", "FIFO"});
  auto jsonl_fifo = make_dataset("ds_jsonlfifo", "");
  hostile::make_fifo(jsonl_fifo + "/ratings.jsonl");
  expect_error_quickly([&] { load_rating_dataset(jsonl_fifo); }, {"ratings.jsonl", "FIFO"});
  auto jsonl_dir = make_dataset("ds_jsonldir", "");
  std::filesystem::remove(jsonl_dir + "/ratings.jsonl");
  std::filesystem::create_directories(jsonl_dir + "/ratings.jsonl");
  expect_error_quickly([&] { load_rating_dataset(jsonl_dir); }, {"ratings.jsonl", "directory"});
  auto scalar = make_dataset("ds_yamlscalar", kFirst, "3\n");
  expect_error_quickly([&] { load_rating_dataset(scalar); }, {"dataset.yaml", "must be a map"});
}

TEST(RatingDataset, ImagesThatAreFifosOrDevicesAreRefused) {
  auto dir = make_dataset("ds_devices", kFirst + "{\"frames\": [\"images/fifo.png\"], \"rating\": 1}\n" +
                                            "{\"frames\": [\"images/zero.png\"], \"rating\": 1}\n");
  hostile::make_fifo(dir + "/images/fifo.png");
  std::filesystem::create_symlink("/dev/zero", dir + "/images/zero.png");
  auto data = load_rating_dataset(dir);
  expect_error_quickly([&] { load_frames(data, 4, 1); }, {"fifo.png", "FIFO", "line 2"});
  data.entries.erase(data.entries.begin() + 1);
  expect_error_quickly([&] { load_frames(data, 4, 2); }, {"zero.png", "character device", "line 3"});
}

TEST(RatingDataset, NumRatingsIsCapped) {
  auto dir = make_dataset("ds_manyratings", kFirst, "num_ratings: 2000000000\n");
  expect_error_quickly([&] { load_rating_dataset(dir); },
                       {"dataset.yaml", "num_ratings must be in 2..100, got 2000000000"});
  auto most = make_dataset("ds_mostratings", kFirst + "{\"frames\": [\"images/1.png\"], \"rating\": 99}\n",
                           "num_ratings: 100\n");
  EXPECT_EQ(load_rating_dataset(most).class_counts().size(), 100u);
}

TEST(RatingDataset, FramePathsMustStayInTheDatasetFolder) {
  auto up = make_dataset("ds_up", kFirst + "{\"frames\": [\"images/../../x.png\"], \"rating\": 1}\n");
  expect_error_quickly([&] { load_rating_dataset(up); },
                       {"ratings.jsonl:2", "'images/../../x.png' leaves the dataset folder", "--allow-outside-paths"});
  // An image outside the folder, named by an absolute path: refused unless allowed.
  auto outside = make_dataset("ds_outside_src", kFirst);
  auto abs = make_dataset("ds_abs", kFirst + "{\"frames\": [\"" + outside + "/images/1.png\"], \"rating\": 1}\n");
  expect_error_quickly([&] { load_rating_dataset(abs); }, {"ratings.jsonl:2", "is absolute", "--allow-outside-paths"});
  DatasetLoadOptions allow;
  allow.allow_outside_paths = true;
  auto data = load_rating_dataset(abs, allow);
  EXPECT_EQ(load_frames(data, 4).size(0), 2);
  // ".." that stays inside is fine.
  auto inside = make_dataset("ds_inside", kFirst + "{\"frames\": [\"images/../images/1.png\"], \"rating\": 1}\n");
  EXPECT_EQ(load_rating_dataset(inside).entries[1].frames[0], "images/../images/1.png");
}

TEST(RatingDataset, NulInAFramePathIsRefused) {
  auto dir = make_dataset("ds_nul", kFirst + "{\"frames\": [\"images/1.png\\u0000../../etc/passwd\"], \"rating\": 1}\n");
  expect_error_quickly([&] { load_rating_dataset(dir); }, {"ratings.jsonl:2", "NUL", "images/1.png?../../etc/passwd"});
  // Even where outside paths are allowed: the C calls would read another file than named.
  DatasetLoadOptions allow;
  allow.allow_outside_paths = true;
  expect_error_quickly([&] { load_rating_dataset(dir, allow); }, {"NUL"});
}

TEST(RatingDataset, DuplicatedKeysAreRefused) {
  auto dir = make_dataset("ds_dupkey", kFirst + "{\"rating\": 0, \"frames\": [\"images/1.png\"], \"rating\": 2}\n");
  expect_error_quickly([&] { load_rating_dataset(dir); }, {"ratings.jsonl:2", "key \"rating\" given twice"});
  // The same key in different objects, or nested, is not a duplicate.
  auto nested = make_dataset("ds_nestedkey",
                             kFirst + "{\"frames\": [\"images/1.png\"], \"rating\": 2, "
                                      "\"meta\": [{\"rating\": 1}, {\"rating\": 1}]}\n");
  EXPECT_EQ(load_rating_dataset(nested).entries[1].rating, 2);
  auto deep = make_dataset("ds_deepdup", kFirst + "{\"frames\": [\"images/1.png\"], \"rating\": 2, "
                                                  "\"meta\": {\"a\": 1, \"a\": 2}}\n");
  expect_error_quickly([&] { load_rating_dataset(deep); }, {"ratings.jsonl:2", "key \"a\" given twice"});
}

}  // namespace
}  // namespace erlvlm::reward
