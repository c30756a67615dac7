#version 330
// Camera pass: textured Lambert shading, smoke (Koschmieder: transmittance exp(-beta d), airlight),
// exposure gain (low light) and the instance id of every pixel. Sensor noise is added on the
// CPU (sim/camera.py), once per pixel rather than once per fragment.
uniform sampler2DArray u_tex;
uniform sampler2D u_wisp;       // tileable noise modulating the smoke density
uniform vec3 u_sun;
uniform float u_ambient;
uniform vec3 u_eye;
uniform float u_beta;
uniform vec3 u_airlight;
uniform vec2 u_drift;
uniform float u_gain;
in vec3 v_world;
in vec3 v_sensor;
in vec3 v_normal;
in vec2 v_uv;
in vec3 v_tint;
flat in float v_layer;
flat in int v_id;
layout(location = 0) out vec4 f_color;
layout(location = 1) out int f_id;

void main() {
    vec3 albedo = texture(u_tex, vec3(v_uv, v_layer)).rgb * v_tint;
    vec3 n = normalize(v_normal);
    float light = u_ambient + (1.0 - u_ambient) * max(dot(n, u_sun), 0.0);
    vec3 c = albedo * light;
    float d = distance(v_world, u_eye);
    if (u_beta > 0.0) {
        float wisp = 0.55 + 0.9 * texture(u_wisp, v_world.xy * 0.025 + u_drift).r;
        float tr = exp(-u_beta * wisp * d);
        c = c * tr + u_airlight * (1.0 - tr);
    }
    c *= u_gain;
    f_color = vec4(clamp(c, 0.0, 1.0), 1.0);
    f_id = v_id;
}
