// Files that readers see whole or not at all: the contents go to a
// temporary file beside the destination, which then replaces it (a rename
// within one directory). A failed write leaves the old file and no
// temporary behind.
#pragma once

#include <functional>
#include <ostream>
#include <string>

namespace taptr {

// `write` fills the stream; throws taptr::Error naming `path` when the file
// cannot be created, written (disk full) or moved into place.
void write_file_atomically(const std::string& path, const std::function<void(std::ostream&)>& write);

void write_text_atomically(const std::string& path, const std::string& text);

}  // namespace taptr
