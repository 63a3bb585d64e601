#pragma once
// Multi-frame segments are sent as one image: the frames tiled row by row (`columns` per row,
// 4-pixel gaps), each with its timestep label "T0", "T1", ... drawn in its top-left corner.
#include <vector>

#include "erlvlm/core/image.h"

namespace erlvlm::teacher {

// Frames of another size than the first are resized to it. Throws Error on no frames.
Image tile_frames(const std::vector<Image>& frames, int columns, int first_timestep = 0);

}  // namespace erlvlm::teacher
