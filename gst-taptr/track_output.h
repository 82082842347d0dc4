/* What the taptr element puts out for each tracked frame: its points as the
 * buffer's GstTaptrPointsMeta (replacing one from upstream), rows of the
 * tracks CSV (tracks_csv_writer.h) for the points being tracked, and,
 * when asked, a "taptr-points" element message (docs/taptr-element.md). */
#pragma once

#include <gst/gst.h>

#include <cstdint>
#include <string>

#include "tracking_session.h"
#include "tracks_csv_writer.h"

namespace gsttaptr {

/* The frame times a message and the CSV report (invalid: GST_CLOCK_TIME_NONE). */
struct FrameTimes {
  GstClockTime stream_time = GST_CLOCK_TIME_NONE;
  GstClockTime running_time = GST_CLOCK_TIME_NONE;
};

class TrackOutput {
 public:
  // The tracks CSV: created (truncated) by open_csv, which throws naming the file.
  void open_csv(const std::string& path) { csv_.open(path); }
  void close_csv() { csv_.close(); }
  bool csv_open() const { return csv_.is_open(); }

  // The frame `item` (tracked) on *buffer, which is made writable: a point
  // is visible where its visibility exceeds `threshold`. `segment` counts
  // the flushes since the start. Posts the message from `element` if
  // `post`. Throws when a CSV row cannot be written.
  void attach(GstElement* element, const HeldItem& item, GstBuffer** buffer, const FrameTimes& times,
              uint64_t segment, double threshold, bool post);
  // Hands the CSV rows written so far to the operating system (once per
  // batch of frames); throws on a write error.
  void flush();

 private:
  TracksCsvWriter csv_;
};

}  // namespace gsttaptr
