/* display.c: the viewer's frames onto its window, the cheapest way there is.
 *
 * On llvmpipe, glDrawPixels of a 1280 x 720 frame takes 4-5 ms (it goes
 * through a texture); an X11 shared-memory image put on the window takes
 * 0.3-0.4 ms (measured: docs/measurements.md, "The blit").  So where the
 * window is an X11 one and the server shares memory (MIT-SHM), the window
 * has no OpenGL context and frames go by XShmPutImage; where the server
 * is remote (no shared memory), by XPutImage; elsewhere (no X11, another
 * pixel layout), by glDrawPixels as before.  Frames are 8-bit B, G, R, A,
 * the top row first, the layout of a 24-bit TrueColor X visual.
 */
#define _POSIX_C_SOURCE 200809L
#include "display.h"

#include <stdlib.h>
#include <string.h>

#ifdef NB_HAVE_X11
#include <X11/Xlib.h>
#include <X11/Xutil.h>
#include <X11/extensions/XShm.h>
#include <sys/ipc.h>
#include <sys/shm.h>
/* glfw3native.h would want Xrandr's headers too: the two calls it has */
Display *glfwGetX11Display(void);
Window glfwGetX11Window(GLFWwindow *window);
#endif

struct nb_display {
    GLFWwindow *win;
    int x11;       /* 1: X11 (no GL context), 0: OpenGL              */
    int w, h;      /* the frame's size                               */
    uint8_t *px;   /* the frame: w x h B G R A, top row first        */
    uint8_t *flip; /* GL: the frame bottom row first                 */
#ifdef NB_HAVE_X11
    Display *dpy;
    Window xwin;
    GC gc;
    XImage *img;
    XShmSegmentInfo shm;
    int shm_on; /* the image is in shared memory, attached */
#endif
};

#ifdef NB_HAVE_X11
static int attach_failed;
static int on_x_error(Display *d, XErrorEvent *e)
{
    attach_failed = 1;
    return 0;
}

/* The default visual is 32-bit pixels of B, G, R bytes. */
static int bgrx_visual(Display *d)
{
    Visual *v = DefaultVisual(d, DefaultScreen(d));
    int n = 0, bpp = 0;
    XPixmapFormatValues *f = XListPixmapFormats(d, &n);
    for (int i = 0; f && i < n; i++)
        if (f[i].depth == DefaultDepth(d, DefaultScreen(d)))
            bpp = f[i].bits_per_pixel;
    if (f)
        XFree(f);
    return bpp == 32 && v->red_mask == 0xff0000 && v->green_mask == 0xff00 &&
           v->blue_mask == 0xff && ImageByteOrder(d) == LSBFirst;
}
#endif

int nb_display_x11(void)
{
#ifdef NB_HAVE_X11
    Display *d = glfwGetX11Display();
    return d && bgrx_visual(d);
#else
    return 0;
#endif
}

nb_display *nb_display_open(GLFWwindow *win, int x11)
{
    nb_display *d = calloc(1, sizeof *d);
    if (!d)
        return NULL;
    d->win = win;
#ifdef NB_HAVE_X11
    if (x11) {
        d->x11 = 1;
        d->dpy = glfwGetX11Display();
        d->xwin = glfwGetX11Window(win);
        d->gc = XCreateGC(d->dpy, d->xwin, 0, NULL);
    }
#endif
    return d;
}

const char *nb_display_kind(const nb_display *d)
{
#ifdef NB_HAVE_X11
    if (d->x11)
        return d->shm_on ? "X11 shared memory" : "X11";
#endif
    return "OpenGL glDrawPixels";
}

#ifdef NB_HAVE_X11
static void x11_drop(nb_display *d)
{
    if (d->img) {
        if (d->shm_on) {
            XShmDetach(d->dpy, &d->shm);
            XSync(d->dpy, False);
            shmdt(d->shm.shmaddr);
        } else {
            free(d->img->data);
        }
        d->img->data = NULL;
        XDestroyImage(d->img);
    }
    d->img = NULL;
    d->shm_on = 0;
    d->px = NULL;
}

/* An image of w x h: shared memory if the server takes it, else plain. */
static int x11_room(nb_display *d, int w, int h)
{
    Visual *vis = DefaultVisual(d->dpy, DefaultScreen(d->dpy));
    const int depth = DefaultDepth(d->dpy, DefaultScreen(d->dpy));
    if (XShmQueryExtension(d->dpy)) {
        d->img = XShmCreateImage(d->dpy, vis, (unsigned)depth, ZPixmap, NULL, &d->shm, (unsigned)w,
                                 (unsigned)h);
        if (d->img && d->img->bytes_per_line == 4 * w) {
            d->shm.shmid = shmget(IPC_PRIVATE, (size_t)w * h * 4, IPC_CREAT | 0600);
            void *at = d->shm.shmid >= 0 ? shmat(d->shm.shmid, NULL, 0) : (void *)-1;
            if (at != (void *)-1) {
                d->shm.shmaddr = d->img->data = at;
                d->shm.readOnly = False;
                attach_failed = 0;
                int (*old)(Display *, XErrorEvent *) = XSetErrorHandler(on_x_error);
                XShmAttach(d->dpy, &d->shm);
                XSync(d->dpy, False);
                XSetErrorHandler(old);
                shmctl(d->shm.shmid, IPC_RMID, NULL); /* gone once both detach */
                if (!attach_failed) {
                    d->shm_on = 1;
                    d->px = (uint8_t *)at;
                    return 1;
                }
                shmdt(at);
            } else if (d->shm.shmid >= 0) {
                shmctl(d->shm.shmid, IPC_RMID, NULL);
            }
        }
        if (d->img) {
            d->img->data = NULL;
            XDestroyImage(d->img);
            d->img = NULL;
        }
    }
    /* a remote server: a plain image, sent whole */
    char *mem = malloc((size_t)w * h * 4);
    if (!mem)
        return 0;
    d->img = XCreateImage(d->dpy, vis, (unsigned)depth, ZPixmap, 0, mem, (unsigned)w, (unsigned)h,
                          32, 4 * w);
    if (!d->img) {
        free(mem);
        return 0;
    }
    d->px = (uint8_t *)mem;
    return 1;
}
#endif

uint8_t *nb_display_frame(nb_display *d, int w, int h)
{
    if (w < 1 || h < 1)
        return NULL;
    if (d->px && d->w == w && d->h == h)
        return d->px;
#ifdef NB_HAVE_X11
    if (d->x11) {
        x11_drop(d);
        d->w = d->h = 0;
        if (!x11_room(d, w, h))
            return NULL;
        memset(d->px, 0, (size_t)w * h * 4);
        d->w = w, d->h = h;
        return d->px;
    }
#endif
    free(d->px);
    free(d->flip);
    d->px = calloc((size_t)w * h, 4);
    d->flip = malloc((size_t)w * h * 4);
    if (!d->px || !d->flip) {
        free(d->px);
        free(d->flip);
        d->px = d->flip = NULL;
        return NULL;
    }
    d->w = w, d->h = h;
    return d->px;
}

void nb_display_present(nb_display *d)
{
    if (!d->px)
        return;
#ifdef NB_HAVE_X11
    if (d->x11) {
        if (d->shm_on)
            XShmPutImage(d->dpy, d->xwin, d->gc, d->img, 0, 0, 0, 0, (unsigned)d->w, (unsigned)d->h,
                         False);
        else
            XPutImage(d->dpy, d->xwin, d->gc, d->img, 0, 0, 0, 0, (unsigned)d->w, (unsigned)d->h);
        XSync(d->dpy, False); /* done with the pixels before they change */
        return;
    }
#endif
    const size_t row = (size_t)d->w * 4; /* GL's rows go bottom first */
    for (int y = 0; y < d->h; y++)
        memcpy(d->flip + (size_t)(d->h - 1 - y) * row, d->px + (size_t)y * row, row);
    glViewport(0, 0, d->w, d->h);
    glRasterPos2f(-1, -1);
    glDrawPixels(d->w, d->h, GL_BGRA, GL_UNSIGNED_BYTE, d->flip);
    glFinish();
    glfwSwapBuffers(d->win);
}

void nb_display_close(nb_display *d)
{
    if (!d)
        return;
#ifdef NB_HAVE_X11
    if (d->x11) {
        x11_drop(d);
        XFreeGC(d->dpy, d->gc);
        free(d);
        return;
    }
#endif
    free(d->px);
    free(d->flip);
    free(d);
}
