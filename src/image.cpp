// image.cpp: image files through OpenImageIO, behind a C interface.
//
// The only C++ in nimbus.  Built as a shared module that image.c loads on
// the first image read or write: OpenImageIO brings some 260 shared
// libraries, and loading them costs about 0.4 s that a run which writes no
// image (a bad option, --help, the viewer) should not pay.  Every
// OpenImageIO call stays in this file; every exception is caught and
// becomes a status.  A file is written under a temporary name beside the
// target and renamed into place, so a failed write leaves no partial file.
#include <OpenImageIO/imageio.h>

#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include <unistd.h>

#include "image.h"

namespace {

nb_status fail(nb_err *err, nb_status s, const std::string &msg)
{
    if (err)
        std::snprintf(err->msg, sizeof err->msg, "%s", msg.c_str());
    return s;
}

const char *extension(const char *path)
{
    const char *slash = std::strrchr(path, '/');
    const char *dot = std::strrchr(path, '.');
    return dot && (!slash || dot > slash) ? dot : "";
}

// PNG: the practice's 8-bit framebuffer: clamp to [0, 1], round, no curve.
std::vector<unsigned char> to_rgb8(int width, int height, const float *rgba)
{
    size_t n = (size_t)width * height;
    std::vector<unsigned char> px(n * 3);
    for (size_t i = 0; i < n; i++)
        for (int c = 0; c < 3; c++) {
            float v = rgba[4 * i + c];
            v = v > 0.0f ? (v < 1.0f ? v : 1.0f) : 0.0f; // NaN becomes 0
            px[3 * i + c] = (unsigned char)std::lround(v * 255.0f);
        }
    return px;
}

nb_status write_file(const char *path, const std::string &tmp, nb_image_format fmt, int width,
                     int height, const float *rgba, nb_err *err)
{
    auto out = OIIO::ImageOutput::create(path);
    if (!out)
        return fail(err, NB_ERR_UNSUPPORTED, std::string(path) + ": no image writer: " +
                                                 OIIO::geterror());
    bool ok;
    if (fmt == NB_IMAGE_PNG) {
        OIIO::ImageSpec spec(width, height, 3, OIIO::TypeDesc::UINT8);
        std::vector<unsigned char> px = to_rgb8(width, height, rgba);
        ok = out->open(tmp, spec) && out->write_image(OIIO::TypeDesc::UINT8, px.data());
    } else {
        OIIO::ImageSpec spec(width, height, 4, OIIO::TypeDesc::FLOAT);
        spec.attribute("compression", "zip");
        ok = out->open(tmp, spec) && out->write_image(OIIO::TypeDesc::FLOAT, rgba);
    }
    ok = out->close() && ok;
    if (!ok)
        return fail(err, NB_ERR_IO, std::string(path) + ": cannot write: " + out->geterror());
    return NB_OK;
}

} // namespace

extern "C" nb_status nb_oiio_write(const char *path, nb_image_format fmt, int width, int height,
                                   const float *rgba, nb_err *err)
{
    try {
        std::string tmp = std::string(path) + ".tmp" + std::to_string(getpid()) + extension(path);
        nb_status s = write_file(path, tmp, fmt, width, height, rgba, err);
        if (s == NB_OK && std::rename(tmp.c_str(), path) != 0)
            s = fail(err, NB_ERR_IO, std::string(path) + ": cannot rename the finished image: " +
                                         std::strerror(errno));
        if (s != NB_OK)
            std::remove(tmp.c_str());
        return s;
    } catch (const std::exception &e) {
        return fail(err, NB_ERR_IO, std::string(path) + ": " + e.what());
    } catch (...) {
        return fail(err, NB_ERR_IO, std::string(path) + ": unknown error writing the image");
    }
}

extern "C" nb_status nb_oiio_read(const char *path, int *width, int *height, float **rgba,
                                  nb_err *err)
{
    *rgba = nullptr;
    try {
        auto in = OIIO::ImageInput::open(path);
        if (!in)
            return fail(err, NB_ERR_IO, std::string(path) + ": cannot read: " + OIIO::geterror());
        const OIIO::ImageSpec &spec = in->spec();
        int w = spec.width, h = spec.height, nc = spec.nchannels;
        if (w < 1 || h < 1 || nc < 1 || (size_t)w * h > ((size_t)1 << 28))
            return fail(err, NB_ERR_FORMAT, std::string(path) + ": unusable image size");
        std::vector<float> px((size_t)w * h * nc);
        if (!in->read_image(0, 0, 0, nc, OIIO::TypeDesc::FLOAT, px.data()))
            return fail(err, NB_ERR_IO, std::string(path) + ": cannot read: " + in->geterror());
        float *out = (float *)std::malloc((size_t)w * h * 4 * sizeof(float));
        if (!out)
            return fail(err, NB_ERR_NOMEM, std::string(path) + ": out of memory");
        for (size_t i = 0; i < (size_t)w * h; i++)
            for (int c = 0; c < 4; c++)
                out[4 * i + c] = c < nc ? px[i * nc + c] : c == 3 ? 1.0f : px[i * nc];
        *width = w;
        *height = h;
        *rgba = out;
        return NB_OK;
    } catch (const std::exception &e) {
        return fail(err, NB_ERR_IO, std::string(path) + ": " + e.what());
    } catch (...) {
        return fail(err, NB_ERR_IO, std::string(path) + ": unknown error reading the image");
    }
}
