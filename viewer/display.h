/* display.h: the viewer's frames onto its window (display.c). */
#ifndef NB_DISPLAY_H
#define NB_DISPLAY_H

#include <GLFW/glfw3.h>
#include <stdint.h>

typedef struct nb_display nb_display;

/* After glfwInit: 1 if frames can go to an X11 window directly (create
 * it with no client API), 0 to draw them with OpenGL. */
int nb_display_x11(void);

nb_display *nb_display_open(GLFWwindow *win, int x11);
void nb_display_close(nb_display *d); /* accepts NULL */

/* The frame to fill: w x h pixels of B, G, R, A bytes, top row first;
 * what it held stays while the size does (NULL: out of memory). */
uint8_t *nb_display_frame(nb_display *d, int w, int h);

/* Puts the frame on the window; its pixels may change on return. */
void nb_display_present(nb_display *d);

/* "X11 shared memory", "X11" or "OpenGL glDrawPixels". */
const char *nb_display_kind(const nb_display *d);

#endif
