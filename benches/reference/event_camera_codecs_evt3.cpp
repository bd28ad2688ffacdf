// The reference EVT3 decoder of ROS 2's event_camera_codecs, timed on a `.raw` file the
// way `cargo bench --bench decoders` times ours, for the side-by-side figure in the
// README (Performance). event_camera_codecs is not vendored: clone it and build with
//   g++ -O3 -march=native -std=c++17 -I event_camera_codecs/include \
//       benches/reference/event_camera_codecs_evt3.cpp -o /tmp/ecc_evt3
//   /tmp/ecc_evt3 ../shared/data/real/prophesee/FILE.raw 1280 720
// Its decoders are templates over the message type; only `events` of the message is
// touched here, so a plain struct stands in for event_camera_msgs/EventPacket.
#include <event_camera_codecs/evt3_decoder.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

struct Packet
{
  std::vector<uint8_t> events;
};

// Counts what the decoder hands out, and sums coordinates so that nothing is optimized away.
struct Counter : public event_camera_codecs::EventProcessor
{
  void eventCD(uint64_t t, uint16_t x, uint16_t y, uint8_t p) override
  {
    events++;
    checksum += t + x + y + p;
  }
  void eventExtTrigger(uint64_t, uint8_t, uint8_t) override { triggers++; }
  void finished() override {}
  void rawData(const char *, size_t) override {}
  uint64_t events{0}, triggers{0}, checksum{0};
};

int main(int argc, char ** argv)
{
  if (argc < 4) {
    std::fprintf(stderr, "usage: %s FILE.raw WIDTH HEIGHT [repeats]\n", argv[0]);
    return 2;
  }
  std::ifstream in(argv[1], std::ios::binary);
  std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  // The `%` header lines, as every EVT3 reader skips them.
  size_t start = 0;
  while (start < bytes.size() && bytes[start] == '%') {
    while (start < bytes.size() && bytes[start] != '\n') start++;
    start++;
  }
  const int repeats = argc > 4 ? std::stoi(argv[4]) : 10;
  const size_t chunk = 1 << 20;  // as our reader's batches: about a megabyte at a time
  double best_s = 1e30;
  Counter last;
  for (int r = 0; r < repeats; r++) {
    Counter counter;
    event_camera_codecs::evt3::Decoder<Packet, Counter> decoder;
    // As a packet's width and height set it: events outside are not handed out.
    decoder.setGeometry(std::stoi(argv[2]), std::stoi(argv[3]));
    auto t0 = std::chrono::steady_clock::now();
    for (size_t at = start; at < bytes.size(); at += chunk) {
      size_t n = std::min(chunk, bytes.size() - at) & ~size_t(1);
      decoder.decode(bytes.data() + at, n, &counter);
    }
    double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    best_s = std::min(best_s, s);
    last = counter;
  }
  std::printf(
    "%s: %llu events, %llu triggers, best of %d: %.2f ms, %.1f Mev/s (checksum %llu)\n", argv[1],
    (unsigned long long)last.events, (unsigned long long)last.triggers, repeats, best_s * 1e3,
    last.events / best_s * 1e-6, (unsigned long long)last.checksum);
  return 0;
}
