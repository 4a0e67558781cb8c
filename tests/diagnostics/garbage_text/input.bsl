shader t() { radiance = color(u) @ $ ` 0x1F; }
éè ☃ ### ;;; }}} {{{
