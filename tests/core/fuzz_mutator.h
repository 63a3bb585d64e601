#pragma once
// Random mutations of a valid input for the deterministic fuzz tests (core and reward).
#include <random>
#include <string>

namespace erlvlm::fuzz {

class Mutator {
 public:
  // `alphabet`: the bytes worth inserting (the format's punctuation, say), besides random ones.
  Mutator(uint64_t seed, std::string alphabet) : rng_(seed), alphabet_(std::move(alphabet)) {}

  // 1-4 edits of `text`: a byte flipped, replaced, inserted or deleted, a span cut, repeated or
  // truncated at.
  std::string operator()(std::string text) {
    const int edits = 1 + static_cast<int>(rng_() % 4);
    for (int e = 0; e < edits; ++e) {
      const size_t at = text.empty() ? 0 : rng_() % text.size();
      const size_t span = 1 + rng_() % 16;
      switch (rng_() % 7) {
        case 0: if (!text.empty()) text[at] = static_cast<char>(text[at] ^ (1 << (rng_() % 8))); break;
        case 1: if (!text.empty()) text[at] = byte(); break;
        case 2: text.insert(text.begin() + static_cast<std::ptrdiff_t>(at), byte()); break;
        case 3: text.erase(at, span); break;
        case 4: text.insert(at, text.substr(at, span)); break;
        case 5: text.resize(at); break;
        default: text.insert(at, std::string(span, byte())); break;
      }
    }
    return text;
  }

 private:
  char byte() {
    if (!alphabet_.empty() && rng_() % 4 != 0) return alphabet_[rng_() % alphabet_.size()];
    return static_cast<char>(rng_() % 256);
  }
  std::mt19937_64 rng_;
  std::string alphabet_;
};

}  // namespace erlvlm::fuzz
