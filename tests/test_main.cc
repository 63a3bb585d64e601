#include <gtest/gtest.h>

#include "erlvlm/core/system.h"

int main(int argc, char** argv) {
  erlvlm::flush_subnormals_to_zero();
  erlvlm::keep_freed_memory_for_reuse();
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
