// JPEG decode check with libjpeg(-turbo): error_exit longjmps back instead of exit(), and every
// warning (emit_message level -1: corrupt data that libjpeg "repairs" with grey blocks) counts
// as a failure, because such a texture would reach the output silently damaged.
#include "stages/ingest/jpeg_check.h"

#include <csetjmp>
#include <cstdio>
#include <vector>

#include <jpeglib.h>

namespace citylod {

namespace {
struct ErrorManager {
  jpeg_error_mgr base;  // first member: libjpeg hands back a pointer to it
  std::jmp_buf jump;
  std::string message;
};

void onError(j_common_ptr cinfo) {
  auto* em = reinterpret_cast<ErrorManager*>(cinfo->err);
  char buf[JMSG_LENGTH_MAX] = {};
  (*cinfo->err->format_message)(cinfo, buf);
  em->message = buf;
  std::longjmp(em->jump, 1);
}

void onMessage(j_common_ptr cinfo, int level) {
  if (level >= 0) return;  // trace messages
  auto* em = reinterpret_cast<ErrorManager*>(cinfo->err);
  if (!em->message.empty()) return;
  char buf[JMSG_LENGTH_MAX] = {};
  (*cinfo->err->format_message)(cinfo, buf);
  em->message = buf;
}

// Everything that has to survive the longjmp lives outside the setjmp frame's locals that
// change after setjmp (C++ objects with destructors must not be skipped either: none here).
std::string decode(const std::uint8_t* data, std::size_t size, std::uint32_t& width, std::uint32_t& height,
                   jpeg_decompress_struct& cinfo, ErrorManager& em, std::vector<JSAMPLE>& row) {
  if (setjmp(em.jump)) return em.message.empty() ? std::string("JPEG decoder failed") : em.message;
  jpeg_create_decompress(&cinfo);
  jpeg_mem_src(&cinfo, data, static_cast<unsigned long>(size));
  if (jpeg_read_header(&cinfo, TRUE) != JPEG_HEADER_OK) return "no JPEG image in the data";
  width = cinfo.image_width;
  height = cinfo.image_height;
  cinfo.scale_num = 1;
  cinfo.scale_denom = 8;
  cinfo.dct_method = JDCT_IFAST;
  cinfo.do_fancy_upsampling = FALSE;
  jpeg_start_decompress(&cinfo);
  row.resize(std::size_t(cinfo.output_width) * std::size_t(cinfo.output_components));
  JSAMPROW rows[1] = {row.data()};
  while (cinfo.output_scanline < cinfo.output_height) jpeg_read_scanlines(&cinfo, rows, 1);
  jpeg_finish_decompress(&cinfo);
  return em.message;
}
}  // namespace

std::string checkJpegDecodes(const std::uint8_t* data, std::size_t size, std::uint32_t& width, std::uint32_t& height) {
  width = height = 0;
  if (size == 0) return "empty JPEG data";
  jpeg_decompress_struct cinfo{};
  ErrorManager em{};
  cinfo.err = jpeg_std_error(&em.base);
  em.base.error_exit = onError;
  em.base.emit_message = onMessage;
  std::vector<JSAMPLE> row;
  std::string result = decode(data, size, width, height, cinfo, em, row);
  jpeg_destroy_decompress(&cinfo);
  return result;
}

}  // namespace citylod
