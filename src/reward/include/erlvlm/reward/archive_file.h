#pragma once
// libtorch archives (models, checkpoints) to and from files with erlvlm's error contract: a full
// disk or a truncated file is one Error naming the file. libtorch's own file writer throws from
// its destructor when the disk fills (an abort, not an error), and its reader names no file.
#include <torch/serialize/input-archive.h>
#include <torch/serialize/output-archive.h>

#include <string>

namespace erlvlm::reward {

// Writes `archive` to `path` atomically (a temporary beside it, then a rename).
void save_archive_file(torch::serialize::OutputArchive& archive, const std::string& path);
void load_archive_file(torch::serialize::InputArchive& archive, const std::string& path);

}  // namespace erlvlm::reward
