/* app.h: the `nimbus` program's own subcommands beside render and view
 * (volumes.c), for main.c: exit statuses. */
#ifndef NB_APP_H
#define NB_APP_H

int nb_app_convert(int argc, char **argv); /* nimbus convert */
int nb_app_info(int argc, char **argv);    /* nimbus info    */

#endif
