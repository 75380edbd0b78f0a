#include "ballchain/atomic_file.hpp"

#include <cstdio>
#include <fstream>

namespace ballchain {

void write_file_atomically(const std::string& path, const std::string& contents) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream file(tmp, std::ios::trunc | std::ios::binary);
    if (!file) throw FileWriteError(path + ": cannot write (is the folder there and writable?)");
    file << contents;
    if (!file.flush()) {
      std::remove(tmp.c_str());
      throw FileWriteError(path + ": write failed");
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw FileWriteError(path + ": cannot replace the file");
  }
}

}  // namespace ballchain
