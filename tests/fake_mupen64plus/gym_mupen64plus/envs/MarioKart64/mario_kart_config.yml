ROM_NAME: 'marioKart.n64'
GFX_PLUGIN: 'mupen64plus-video-glide64mk2'
