// ImageNets with a reference image: each layer computes only the outputs that an image's
// differences from the reference reach, the others taken from the reference's activations
// (conv_infer_kernel.h, ImageNets::set_reference). The same rewards bit for bit.
#include <algorithm>
#include <atomic>
#include <cstring>

#include "conv_infer_kernel.h"
#include "erlvlm/core/error.h"

namespace erlvlm::reward::kernels {

namespace {
// The outputs of a layer (kernel, stride, `side` outputs a row) whose windows reach the input
// pixels of `in`; empty (y0 >= y1 or x0 >= x1) where none does.
template <typename Box>
Box outputs_reaching(const Box& in, int64_t kernel, int64_t stride, int64_t side) {
  auto first = [&](int64_t v) { return v - kernel + 1 <= 0 ? 0 : (v - kernel + 1 + stride - 1) / stride; };
  auto end = [&](int64_t v) { return std::min(side, (v - 1) / stride + 1); };
  return {first(in.y0), end(in.y1), first(in.x0), end(in.x1)};
}
template <typename Box>
bool empty(const Box& b) { return b.y0 >= b.y1 || b.x0 >= b.x1; }

// The box of pixels where two images [size, size, channels] differ (compared bit for bit);
// false where they are the same.
template <typename T, typename Box>
bool differing_box(const T* a, const T* b, int64_t size, int64_t channels, Box* box) {
  const int64_t row = size * channels;
  const size_t pixel_bytes = static_cast<size_t>(channels) * sizeof(T);
  auto row_differs = [&](int64_t y) { return std::memcmp(a + y * row, b + y * row, row * sizeof(T)) != 0; };
  auto pixel_differs = [&](int64_t y, int64_t x) {
    return std::memcmp(a + y * row + x * channels, b + y * row + x * channels, pixel_bytes) != 0;
  };
  int64_t y0 = 0, y1 = size;
  while (y0 < size && !row_differs(y0)) ++y0;
  if (y0 == size) return false;
  while (!row_differs(y1 - 1)) --y1;
  int64_t x0 = size, x1 = 0;  // each row is searched only outside the columns found so far
  for (int64_t y = y0; y < y1; ++y) {
    for (int64_t x = 0; x < x0; ++x)
      if (pixel_differs(y, x)) x0 = x;
    for (int64_t x = size - 1; x >= x1; --x)
      if (pixel_differs(y, x)) x1 = x + 1;
  }
  *box = {y0, y1, x0, x1};
  return true;
}

// Copies the outputs of `box` from one activation map [side, side, filters] to another.
template <typename T, typename Box>
void copy_box(const T* from, T* to, int64_t side, int64_t filters, const Box& box) {
  for (int64_t y = box.y0; y < box.y1; ++y) {
    const int64_t at = (y * side + box.x0) * filters;
    std::memcpy(to + at, from + at, static_cast<size_t>((box.x1 - box.x0) * filters) * sizeof(T));
  }
}

std::atomic<uint64_t> next_reference_id{1};
}  // namespace

template <typename T>
int64_t ImageNets<T>::first_offset(int64_t m) const {
  return m * sides_[0] * sides_[0] * first_.filters();
}

template <typename T>
void ImageNets<T>::forward_in_place(const T* image, const Box& changed, Activations& acts, float* out,
                                    int64_t member_stride, std::vector<Box>* computed) const {
  const int64_t members = static_cast<int64_t>(heads_.size());
  const Box box1 = outputs_reaching(changed, first_.kernel(), first_.stride(), sides_[0]);
  if (!empty(box1)) {
    thread_local std::vector<T*> first_out;
    first_out.resize(members);
    for (int64_t m = 0; m < members; ++m) first_out[m] = acts.first.data() + first_offset(m);
    first_.run_box(image, image_size_, image_size_, first_out.data(), box1);
  }
  if (computed) computed->push_back(box1);
  for (int64_t m = 0; m < members; ++m) {
    const T* in = acts.first.data() + first_offset(m);
    Box box = box1;
    for (size_t l = 0; l < rest_[m].size(); ++l) {
      const auto& layer = rest_[m][l];
      T* dst = acts.rest[m][l].data();
      // Once no output changes, no later layer's does either.
      if (!empty(box)) box = outputs_reaching(box, layer.kernel(), layer.stride(), sides_[l + 1]);
      if (!empty(box)) layer.run_box(in, sides_[l], sides_[l], &dst, box);
      if (computed) computed->push_back(box);
      in = dst;
    }
    out[m * member_stride] = member_reward(m, in);
  }
}

template <typename T>
void ImageNets<T>::set_reference(const T* image) {
  if (!image) {
    reference_image_.clear();
    reference_ = {};
    return;
  }
  if (heads_.empty()) throw Error("internal: inference nets not packed");
  reference_image_.assign(image, image + image_size_ * image_size_ * first_.channels());
  compute_reference();
}

template <typename T>
void ImageNets<T>::compute_reference() {
  const int64_t members = static_cast<int64_t>(heads_.size());
  reference_.first.assign(static_cast<size_t>(members * sides_[0] * sides_[0] * first_.filters()), T{});
  reference_.rest.assign(members, {});
  for (int64_t m = 0; m < members; ++m)
    for (size_t l = 0; l < rest_[m].size(); ++l)
      reference_.rest[m].emplace_back(static_cast<size_t>(sides_[l + 1] * sides_[l + 1] * rest_[m][l].filters()));
  reference_rewards_.assign(members, 0.0f);
  const Box whole{0, image_size_, 0, image_size_};
  forward_in_place(reference_image_.data(), whole, reference_, reference_rewards_.data(), 1, nullptr);
  reference_id_ = next_reference_id++;
}

template <typename T>
void ImageNets<T>::rewards_against_reference(const T* images, int64_t n, float* out, int64_t member_stride) const {
  const int64_t members = static_cast<int64_t>(heads_.size());
  // This thread's copy of the reference's activations: each image's boxes are computed into
  // it, then copied back from the reference.
  thread_local struct {
    uint64_t id = 0;
    Activations acts;
    std::vector<Box> computed;
  } work;
  if (work.id != reference_id_) work.acts = reference_, work.id = reference_id_;
  const int64_t image_elements = image_size_ * image_size_ * first_.channels();
  for (int64_t i = 0; i < n; ++i) {
    const T* image = images + i * image_elements;
    Box changed;
    if (!differing_box(image, reference_image_.data(), image_size_, first_.channels(), &changed)) {
      for (int64_t m = 0; m < members; ++m) out[m * member_stride + i] = reference_rewards_[m];
      continue;
    }
    // Changes that reach every conv1 output leave nothing to reuse: the plain path, without
    // copying the reference's activations back.
    const Box box1 = outputs_reaching(changed, first_.kernel(), first_.stride(), sides_[0]);
    if (box1.y0 == 0 && box1.x0 == 0 && box1.y1 == sides_[0] && box1.x1 == sides_[0]) {
      image_rewards(image, out + i, member_stride);
      continue;
    }
    work.computed.clear();
    forward_in_place(image, changed, work.acts, out + i, member_stride, &work.computed);
    size_t k = 1;  // computed[0] is box1
    if (!empty(box1))
      for (int64_t m = 0; m < members; ++m)
        copy_box(reference_.first.data() + first_offset(m), work.acts.first.data() + first_offset(m), sides_[0],
                 first_.filters(), box1);
    for (int64_t m = 0; m < members; ++m)
      for (size_t l = 0; l < rest_[m].size(); ++l) {
        const Box& box = work.computed[k++];
        if (!empty(box))
          copy_box(reference_.rest[m][l].data(), work.acts.rest[m][l].data(), sides_[l + 1], rest_[m][l].filters(),
                   box);
      }
  }
}

template void ImageNets<uint16_t>::set_reference(const uint16_t*);
template void ImageNets<float>::set_reference(const float*);
template void ImageNets<uint16_t>::compute_reference();
template void ImageNets<float>::compute_reference();
template void ImageNets<uint16_t>::rewards_against_reference(const uint16_t*, int64_t, float*, int64_t) const;
template void ImageNets<float>::rewards_against_reference(const float*, int64_t, float*, int64_t) const;

}  // namespace erlvlm::reward::kernels
