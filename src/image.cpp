// image.cpp: image files through OpenImageIO, behind a C interface.
//
// The only C++ in nimbus.  Built as a shared module that image.c loads on
// the first read, or the first write of a format other than PNG and EXR
// (those go through libpng and OpenEXR's C API): OpenImageIO brings some
// 260 shared libraries, and loading them costs about 0.4 s that a run
// which does not need them should not pay.  Every OpenImageIO call stays
// in this file; every exception is caught and becomes a status.  image.c
// owns the temporary file and the rename; this writes the temporary.
#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "image.h"

namespace
{

nb_status fail(nb_err *err, nb_status s, const std::string &msg)
{
    if (err)
        std::snprintf(err->msg, sizeof err->msg, "%s", msg.c_str());
    return s;
}

nb_status write_file(const char *path, const char *tmp, int width, int height, int channels,
                     int float32, const void *px, nb_err *err)
{
    auto out = OIIO::ImageOutput::create(path);
    if (!out)
        return fail(err, NB_ERR_UNSUPPORTED,
                    std::string(path) + ": no image writer: " + OIIO::geterror());
    OIIO::TypeDesc type = float32 ? OIIO::TypeDesc::FLOAT : OIIO::TypeDesc::UINT8;
    OIIO::ImageSpec spec(width, height, channels, type);
    if (float32)
        spec.attribute("compression", "zip");
    // Formats that can, encode into memory, and the bytes are written here,
    // every write checked: libjpeg's own file writer calls exit() when a
    // write fails (a full disk ended the program, the viewer with it).
    OIIO::Filesystem::IOVecOutput mem;
    bool in_memory = out->supports("ioproxy") && out->set_ioproxy(&mem);
    bool ok = out->open(tmp, spec) && out->write_image(type, px);
    ok = out->close() && ok;
    if (!ok)
        return fail(err, NB_ERR_IO, std::string(path) + ": cannot write: " + out->geterror());
    if (!in_memory)
        return NB_OK;
    std::FILE *f = std::fopen(tmp, "wb");
    const std::vector<unsigned char> &bytes = mem.buffer();
    ok = f && std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size();
    int e = ok ? 0 : errno;
    if (f && std::fclose(f) != 0 && ok)
        ok = false, e = errno;
    if (!ok)
        return fail(err, NB_ERR_IO, std::string(path) + ": cannot write: " + std::strerror(e));
    return NB_OK;
}

} // namespace

extern "C" nb_status nb_oiio_write(const char *path, const char *tmp, int width, int height,
                                   int channels, int float32, const void *px, nb_err *err)
{
    try {
        return write_file(path, tmp, width, height, channels, float32, px, err);
    } catch (const std::exception &e) {
        return fail(err, NB_ERR_IO, std::string(path) + ": " + e.what());
    } catch (...) {
        return fail(err, NB_ERR_IO, std::string(path) + ": unknown error writing the image");
    }
}

extern "C" nb_status nb_oiio_read(const char *path, int *width, int *height, float **rgba,
                                  void *(*alloc)(size_t n), nb_err *err)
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
        float *out = (float *)alloc((size_t)w * h * 4 * sizeof(float));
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
