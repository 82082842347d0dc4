#include "tracks_csv_writer.h"

#include <glib.h>

#include <cerrno>
#include <cinttypes>
#include <cstring>
#include <stdexcept>

namespace gsttaptr {

TracksCsvWriter::~TracksCsvWriter() {
  if (file_) std::fclose(file_);
}

void TracksCsvWriter::check(bool ok, const char* what) {
  if (ok) return;
  const std::string reason = errno ? std::strerror(errno) : "unknown error";
  throw std::runtime_error(std::string(what) + " \"" + path_ + "\": " + reason);
}

void TracksCsvWriter::open(const std::string& path) {
  close();
  path_ = path;
  errno = 0;
  file_ = std::fopen(path.c_str(), "w");
  check(file_ != nullptr, "cannot create the tracks file");
  errno = 0;
  check(std::fputs("frame,pts_ns,id,x,y,visible,visibility,segment,stream_time_ns\n", file_) >= 0, "cannot write the tracks file");
}

void TracksCsvWriter::write_row(uint64_t frame, int64_t pts_ns, unsigned id, double x, double y, bool visible,
                                double visibility, uint64_t segment, int64_t stream_time_ns) {
  if (!file_) return;
  // g_ascii_formatd: a '.' decimal separator whatever the application's locale.
  char xs[G_ASCII_DTOSTR_BUF_SIZE], ys[G_ASCII_DTOSTR_BUF_SIZE], vs[G_ASCII_DTOSTR_BUF_SIZE];
  g_ascii_formatd(xs, sizeof xs, "%.3f", x);
  g_ascii_formatd(ys, sizeof ys, "%.3f", y);
  g_ascii_formatd(vs, sizeof vs, "%.4f", visibility);
  errno = 0;
  check(std::fprintf(file_, "%" PRIu64 ",%" PRId64 ",%u,%s,%s,%d,%s,%" PRIu64 ",%" PRId64 "\n", frame,
                     pts_ns < 0 ? int64_t{-1} : pts_ns, id, xs, ys, visible ? 1 : 0, vs, segment,
                     stream_time_ns < 0 ? int64_t{-1} : stream_time_ns) >= 0,
        "cannot write the tracks file");
}

void TracksCsvWriter::flush() {
  if (!file_) return;
  errno = 0;
  check(std::fflush(file_) == 0, "cannot write the tracks file");
}

void TracksCsvWriter::close() {
  if (!file_) return;
  std::FILE* f = file_;
  file_ = nullptr;
  errno = 0;
  const bool ok = std::fflush(f) == 0 && !std::ferror(f);
  const bool closed = std::fclose(f) == 0;
  check(ok && closed, "cannot write the tracks file");
}

}  // namespace gsttaptr
