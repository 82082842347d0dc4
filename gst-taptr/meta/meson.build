# libgsttaptrmeta: the public per-buffer point metadata (header, pkg-config, GIR).
gsttaptrmeta_headers = files('gsttaptrmeta.h')
gsttaptrmeta_sources = files('gsttaptrmeta.c')
gsttaptrmeta_lib = library('gsttaptrmeta', gsttaptrmeta_sources,
  c_args : ['-DG_LOG_DOMAIN="GstTaptr"', '-Wno-unused-parameter'],
  version : meson.project_version(), soversion : '0',
  dependencies : [gst_dep, gst_video_dep], install : true)
install_headers(gsttaptrmeta_headers, subdir : 'gstreamer-1.0/gst/taptr')

pkgconfig = import('pkgconfig')
pkgconfig.generate(gsttaptrmeta_lib,
  filebase : 'gsttaptrmeta-1.0',
  name : 'gsttaptrmeta-1.0',
  description : 'Point metadata of the TAPTR point tracker (GstTaptrPointsMeta)',
  subdirs : 'gstreamer-1.0',
  requires : ['gstreamer-1.0', 'gstreamer-video-1.0'])

gsttaptrmeta_gir_deps = []
gir_scanner = find_program('g-ir-scanner', required : false)
if gir_scanner.found()
  gnome = import('gnome')
  gsttaptrmeta_gir = gnome.generate_gir(gsttaptrmeta_lib,
    sources : [gsttaptrmeta_sources, gsttaptrmeta_headers],
    namespace : 'GstTaptr',
    nsversion : '1.0',
    identifier_prefix : ['GstTaptr', 'Gst'],
    symbol_prefix : ['gst_taptr', 'gst'],
    includes : ['Gst-1.0', 'GstVideo-1.0'],
    header : 'gst/taptr/gsttaptrmeta.h',
    export_packages : 'gsttaptrmeta-1.0',
    dependencies : [gst_dep, gst_video_dep],
    # The meta API type registers its tags with quarks made by gst_init().
    extra_args : ['--quiet', '--warn-all',
      '--add-init-section=extern void gst_init(gint*,gchar**);gst_init(NULL,NULL);'],
    install : true)
  gsttaptrmeta_gir_deps += gsttaptrmeta_gir
endif

gsttaptrmeta_dep = declare_dependency(link_with : gsttaptrmeta_lib,
  include_directories : include_directories('.'), dependencies : [gst_dep, gst_video_dep])
