// SPDX-License-Identifier: BSD-3-Clause
// An outside project against ballchain::lcm: an estimate as a shape_t
// message, encoded and decoded with the installed generated header.
#include <ballchain/lcm/convert.hpp>
#include <ballchain/server/latency_stats.hpp>
#include <ballchain/shape_t.hpp>

#include <iostream>
#include <vector>

int main() {
  ballchain::ShapeEstimate e;
  e.status = ballchain::EstimateStatus::kConverged;
  e.ball_m.resize(3, 2);
  e.ball_m.setOnes();
  const ballchain::shape_t msg = ballchain::lcm::to_message(e, 42, 7, 3);
  std::vector<char> buffer(static_cast<std::size_t>(msg.getEncodedSize()));
  if (msg.encode(buffer.data(), 0, static_cast<int>(buffer.size())) < 0) return 1;
  ballchain::shape_t back;
  if (back.decode(buffer.data(), 0, static_cast<int>(buffer.size())) < 0) return 1;
  const bool ok = back.utime == 42 && back.seq == 7 && back.num_balls == 2 && ballchain::lcm::usable(back);
  // ballchain::server: the engine's latency statistics.
  ballchain::server::LatencyStats latency;
  latency.record(1500);
  const bool server_ok = latency.snapshot().count == 1;
  std::cout << "server latency stats " << (server_ok ? "ok" : "FAILED") << ", ";
  std::cout << "shape_t round trip " << (ok ? "ok" : "FAILED") << "\n";
  return ok && server_ok ? 0 : 1;
}
