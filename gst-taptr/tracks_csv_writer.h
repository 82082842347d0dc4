/* The tracks CSV of the taptr element (`tracks-location`): one row per
 * point and output frame,
 * "frame,pts_ns,id,x,y,visible,visibility,segment,stream_time_ns", after a
 * header line (segment: flushes since the start, so that (segment, frame,
 * id) is unique in a file; stream_time_ns: the frame's stream time, -1
 * without one). Rows are buffered and handed to the operating system by
 * flush(), which the element calls once per decoded window, so a killed
 * pipeline loses at most the rows of one window. Errors (open, write) throw
 * std::runtime_error naming the file. */
#pragma once

#include <cstdint>
#include <cstdio>
#include <string>

namespace gsttaptr {

class TracksCsvWriter {
 public:
  TracksCsvWriter() = default;
  ~TracksCsvWriter();
  TracksCsvWriter(const TracksCsvWriter&) = delete;
  TracksCsvWriter& operator=(const TracksCsvWriter&) = delete;

  // Creates (truncates) the file and writes the header.
  void open(const std::string& path);
  bool is_open() const { return file_ != nullptr; }
  // pts_ns < 0: no timestamp (written as -1).
  void write_row(uint64_t frame, int64_t pts_ns, unsigned id, double x, double y, bool visible, double visibility,
                 uint64_t segment, int64_t stream_time_ns);
  void flush();
  void close();  // flushes; throws if the last writes failed
  const std::string& path() const { return path_; }

 private:
  void check(bool ok, const char* what);

  std::FILE* file_ = nullptr;
  std::string path_;
};

}  // namespace gsttaptr
