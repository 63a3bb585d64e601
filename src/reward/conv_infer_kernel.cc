// The inference kernels' packing, their choice of loops (conv_infer_avx512.cc,
// conv_infer_avx2.cc: kernel_level.h) and the nets without a reference image
// (image_nets_reference.cc has those with one).
#include "conv_infer_kernel.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>

#include "conv_infer_isa.h"
#include "conv_shape.h"
#include "erlvlm/core/error.h"
#include "kernel_level.h"

namespace erlvlm::reward::kernels {

namespace {
// A weight as the precision keeps it.
template <typename T>
float kept(float w) {
  if constexpr (ConvRelu<T>::kBf16) return bf16_value(bf16_bits(w));
  else return w;
}
}  // namespace

float bf16_value(uint16_t bits) {
  const uint32_t u = static_cast<uint32_t>(bits) << 16;
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}

template <typename T>
void ConvRelu<T>::pack(const std::vector<const float*>& weights, const std::vector<const float*>& biases,
                       int64_t filters, int64_t channels, int64_t kernel, int64_t stride) {
  if (weights.empty() || weights.size() != biases.size() || filters < 16 || filters % 16 != 0 || channels < 1 ||
      kernel < 1 || stride < 1)
    throw Error("internal: bad inference convolution shape");
  filters_ = filters, channels_ = channels, kernel_ = kernel, stride_ = stride;
  banks_ = static_cast<int64_t>(weights.size());
  const int64_t blocks = banks_ * filters / 16;
  const int64_t row_inputs = kernel * channels, row_units = units_per_row(row_inputs);
  units_.assign(kernel * row_units * blocks * 16, 0);
  bias_.assign(blocks * 16, 0.0f);
  for (int64_t bank = 0; bank < banks_; ++bank)
    for (int64_t f = 0; f < filters; ++f) {
      const int64_t lane = bank * filters + f;  // = block * 16 + filter within the block
      bias_[lane] = kept<T>(biases[bank][f]);
      // Input j of a kernel row: pixel kx = j / channels, channel j % channels.
      auto weight = [&](int64_t ky, int64_t j) {
        return weights[bank][((f * channels + j % channels) * kernel + ky) * kernel + j / channels];
      };
      for (int64_t ky = 0; ky < kernel; ++ky)
        for (int64_t u = 0; u < row_units; ++u) {
          auto& slot = units_[(ky * row_units + u) * blocks * 16 + lane];
          if constexpr (kBf16) {
            uint32_t pair = static_cast<uint32_t>(bf16_bits(weight(ky, 2 * u)));
            if (2 * u + 1 < row_inputs) pair |= static_cast<uint32_t>(bf16_bits(weight(ky, 2 * u + 1))) << 16;
            slot = pair;
          } else {
            slot = weight(ky, u);
          }
        }
    }
}

template <typename T>
int64_t ConvRelu<T>::output_size(int64_t input_size) const { return conv_output_size(input_size, kernel_, stride_); }

template <typename T>
void ConvRelu<T>::run(const T* images, int64_t n, int64_t height, int64_t width, T* const* out) const {
  if (banks_ == 0) throw Error("internal: inference convolution not packed");  // before output_size
  run_strided(images, n, height, width, width * channels_, out, 0, output_size(width) * filters_);
}

template <typename T>
void ConvRelu<T>::run_box(const T* image, int64_t height, int64_t width, T* const* out, const Box& box) const {
  if (banks_ == 0) throw Error("internal: inference convolution not packed");
  const int64_t oh = output_size(height), ow = output_size(width);
  if (box.y0 < 0 || box.x0 < 0 || box.y1 > oh || box.x1 > ow || box.y0 >= box.y1 || box.x0 >= box.x1)
    throw Error("internal: convolution box outside the output");
  // The box's windows as an image of their own, whose rows lie a whole input row apart.
  const T* corner = image + (box.y0 * stride_ * width + box.x0 * stride_) * channels_;
  run_strided(corner, 1, (box.y1 - box.y0 - 1) * stride_ + kernel_, (box.x1 - box.x0 - 1) * stride_ + kernel_,
              width * channels_, out, (box.y0 * ow + box.x0) * filters_, ow * filters_);
}

template <typename T>
void ConvRelu<T>::run_strided(const T* images, int64_t n, int64_t height, int64_t width, int64_t row_stride,
                              T* const* out, int64_t out_offset, int64_t out_pitch) const {
  if (output_size(height) < 1 || output_size(width) < 1) throw Error("internal: image smaller than the kernel");
  const int64_t row_inputs = kernel_ * channels_, blocks = banks_ * filters_ / 16, per_bank = filters_ / 16;
  const int64_t full_units = kBf16 ? row_inputs / 2 : row_inputs;  // without a half pair
  const Geometry g{row_stride, stride_ * channels_, kernel_, full_units, units_per_row(row_inputs), blocks,
                   filters_, out_pitch};
  // Each block's first output element; reused, as this runs for every layer of every image.
  thread_local std::vector<T*> block_out;
  block_out.resize(blocks);
  for (int64_t b = 0; b < blocks; ++b) block_out[b] = out[b / per_bank] + out_offset + 16 * (b % per_bank);
  if (level() < level_for(kBf16)) throw Error("internal: the inference kernels do not run at this CPU level");
  if constexpr (!kBf16) {
    if (level() < CpuLevel::Avx512)
      return avx2::conv_layer(images, n, height, width, stride_, g, units_.data(), bias_.data(), block_out.data());
  }
  avx512::conv_layer<T>(images, n, height, width, stride_, g, units_.data(), bias_.data(), block_out.data());
}

template <typename T>
void ImageNets<T>::pack(const std::vector<Member>& members, int64_t image_size) {
  if (members.empty() || members[0].convs.empty()) throw Error("internal: no inference nets to pack");
  const auto& shape = members[0].convs;
  std::vector<const float*> weights, biases;
  for (const auto& m : members) {
    if (m.convs.size() != shape.size()) throw Error("internal: inference nets of different depths");
    weights.push_back(m.convs[0].weight);
    biases.push_back(m.convs[0].bias);
  }
  first_.pack(weights, biases, shape[0].filters, shape[0].channels, shape[0].kernel, shape[0].stride);
  int64_t side = first_.output_size(image_size);
  sides_ = {side};
  rest_.assign(members.size(), {});
  for (size_t m = 0; m < members.size(); ++m)
    for (size_t l = 1; l < shape.size(); ++l) {
      const auto& layer = members[m].convs[l];
      rest_[m].emplace_back();
      rest_[m].back().pack({layer.weight}, {layer.bias}, layer.filters, layer.channels, layer.kernel, layer.stride);
      if (m == 0) side = rest_[m].back().output_size(side), sides_.push_back(side);
    }
  if (side < 1) throw Error("internal: image too small for the inference nets");
  image_size_ = image_size;
  // The head reads the last activations channels-last: its weights reordered from torch's
  // flatten order (channel, y, x) to (y, x, channel).
  const int64_t channels = shape.back().filters, plane = side * side;
  heads_.assign(members.size(), CacheAlignedVector<float>(channels * plane));
  head_bias_.assign(members.size(), 0.0f);
  for (size_t m = 0; m < members.size(); ++m) {
    for (int64_t c = 0; c < channels; ++c)
      for (int64_t q = 0; q < plane; ++q)
        heads_[m][q * channels + c] = kept<T>(members[m].head_weight[c * plane + q]);
    head_bias_[m] = kept<T>(members[m].head_bias);
  }
  // The reference is kept across new weights; an image of another size has none.
  if (has_reference() && static_cast<int64_t>(reference_image_.size()) != image_size * image_size * first_.channels())
    set_reference(nullptr);
  if (has_reference()) compute_reference();
}

template <typename T>
void ImageNets<T>::rewards(const T* images, int64_t n, int64_t size, float* out, int64_t member_stride) const {
  if (heads_.empty()) throw Error("internal: inference nets not packed");
  if (size != image_size_)
    throw Error("internal: inference nets packed for " + std::to_string(image_size_) + " px images, given " +
                std::to_string(size));
  if (has_reference()) return rewards_against_reference(images, n, out, member_stride);
  for (int64_t i = 0; i < n; ++i) image_rewards(images + i * size * size * first_.channels(), out + i, member_stride);
}

template <typename T>
void ImageNets<T>::image_rewards(const T* image, float* out, int64_t member_stride) const {
  const int64_t members = static_cast<int64_t>(heads_.size());
  // One image's activations, reused from call to call on this thread (fresh pages are dear), on
  // cache lines for the layers' whole-line stores.
  thread_local CacheAlignedVector<T> first, ping, pong;
  thread_local std::vector<T*> first_out;
  first.resize(static_cast<size_t>(members * sides_[0] * sides_[0] * first_.filters()));
  first_out.resize(members);
  for (int64_t m = 0; m < members; ++m) first_out[m] = first.data() + first_offset(m);
  first_.run(image, 1, image_size_, image_size_, first_out.data());
  for (int64_t m = 0; m < members; ++m) {
    const T* in = first_out[m];
    int64_t side = sides_[0];
    for (const auto& layer : rest_[m]) {
      auto& next = in == ping.data() ? pong : ping;
      const int64_t out_side = layer.output_size(side);
      next.resize(static_cast<size_t>(out_side * out_side * layer.filters()));
      T* dst = next.data();
      layer.run(in, 1, side, side, &dst);
      in = dst, side = out_side;
    }
    out[m * member_stride] = member_reward(m, in);
  }
}

template <typename T>
float ImageNets<T>::member_reward(int64_t m, const T* last) const {
  const auto& w = heads_[m];
  const int64_t inputs = static_cast<int64_t>(w.size());
  float sum;
  if constexpr (std::is_same_v<T, float>)
    sum = level() >= CpuLevel::Avx512 ? avx512::head_dot(last, w.data(), inputs) : avx2::head_dot(last, w.data(), inputs);
  else
    sum = avx512::head_dot(last, w.data(), inputs);
  return std::tanh(sum + head_bias_[m]);
}

template <typename T>
int64_t ImageNets<T>::first_offset(int64_t m) const {
  return m * sides_[0] * sides_[0] * first_.filters();
}

template class ConvRelu<uint16_t>;
template class ConvRelu<float>;
template class ImageNets<uint16_t>;
template class ImageNets<float>;

}  // namespace erlvlm::reward::kernels