/* exr.c: OpenEXR through its C API (OpenEXRCore): 32-bit float RGBA,
 * unclamped, ZIP-compressed scanlines, in one part. */
#include <openexr.h>
#include <string.h>

#include "image.h"
#include "internal.h"

typedef struct exr_failure {
    char msg[200];
} exr_failure;

/* The failure of the write in progress on this thread.  (The handler must
 * not ask the context for its user data: OpenEXR calls it holding the
 * context's lock, and exr_get_user_data takes it again: a full disk hung
 * the writer forever.) */
static _Thread_local exr_failure *current;

static void on_error(exr_const_context_t ctx, exr_result_t code, const char *msg)
{
    (void)ctx;
    if (current && !current->msg[0])
        snprintf(current->msg, sizeof current->msg, "%s",
                 msg ? msg : exr_get_default_error_message(code));
}

/* Points the pipeline's channels (A, B, G, R: the file's order) at the
 * interleaved rows from y on. */
static void point_channels(exr_encode_pipeline_t *enc, const float *rgba, int width, int y)
{
    for (int i = 0; i < enc->channel_count; i++) {
        exr_coding_channel_info_t *c = &enc->channels[i];
        int at = (int)(strchr("RGBA", c->channel_name[0]) - "RGBA");
        c->encode_from_ptr = (const uint8_t *)(rgba + ((size_t)y * width) * 4 + at);
        c->user_pixel_stride = 4 * sizeof *rgba;
        c->user_line_stride = 4 * sizeof *rgba * width;
        c->user_bytes_per_element = sizeof *rgba;
        c->user_data_type = EXR_PIXEL_FLOAT;
    }
}

static exr_result_t write_chunks(exr_context_t ctx, int part, int width, int height,
                                 const float *rgba)
{
    int lines = 1;
    exr_result_t rv = exr_get_scanlines_per_chunk(ctx, part, &lines);
    exr_encode_pipeline_t enc = EXR_ENCODE_PIPELINE_INITIALIZER;
    for (int y = 0, first = 1; rv == EXR_ERR_SUCCESS && y < height; y += lines, first = 0) {
        exr_chunk_info_t ci;
        rv = exr_write_scanline_chunk_info(ctx, part, y, &ci);
        if (rv == EXR_ERR_SUCCESS)
            rv = first ? exr_encoding_initialize(ctx, part, &ci, &enc)
                       : exr_encoding_update(ctx, part, &ci, &enc);
        if (rv != EXR_ERR_SUCCESS)
            break;
        point_channels(&enc, rgba, width, y);
        if (first)
            rv = exr_encoding_choose_default_routines(ctx, part, &enc);
        if (rv == EXR_ERR_SUCCESS)
            rv = exr_encoding_run(ctx, part, &enc);
    }
    exr_encoding_destroy(ctx, &enc);
    return rv;
}

nb_status nb_exr_write(const char *tmp, const char *name, int width, int height, const float *rgba,
                       nb_err *err)
{
    exr_failure failure = { "" };
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.error_handler_fn = on_error;
    current = &failure;
    exr_context_t ctx = NULL;
    int part = 0;
    exr_result_t rv = exr_start_write(&ctx, tmp, EXR_WRITE_FILE_DIRECTLY, &init);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_add_part(ctx, NULL, EXR_STORAGE_SCANLINE, &part);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_initialize_required_attr_simple(ctx, part, width, height, EXR_COMPRESSION_ZIP);
    for (int c = 0; c < 4 && rv == EXR_ERR_SUCCESS; c++)
        rv = exr_add_channel(ctx, part, (const char[2]){ "RGBA"[c], 0 }, EXR_PIXEL_FLOAT,
                             EXR_PERCEPTUALLY_LINEAR, 1, 1);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_write_header(ctx);
    if (rv == EXR_ERR_SUCCESS)
        rv = write_chunks(ctx, part, width, height, rgba);
    exr_result_t fin = ctx ? exr_finish(&ctx) : EXR_ERR_SUCCESS;
    if (rv == EXR_ERR_SUCCESS)
        rv = fin;
    current = NULL;
    if (rv == EXR_ERR_SUCCESS)
        return NB_OK;
    return nb_fail(err, rv == EXR_ERR_OUT_OF_MEMORY ? NB_ERR_NOMEM : NB_ERR_IO,
                   "%s: cannot write: %s", name,
                   failure.msg[0] ? failure.msg : exr_get_default_error_message(rv));
}
