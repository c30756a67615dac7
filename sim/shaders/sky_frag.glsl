#version 330
uniform vec3 u_zenith;
uniform vec3 u_horizon;
uniform float u_beta;
uniform vec3 u_airlight;
uniform float u_gain;
in vec3 v_ray;
layout(location = 0) out vec4 f_color;
layout(location = 1) out int f_id;

void main() {
    vec3 dir = normalize(v_ray);
    vec3 c = mix(u_horizon, u_zenith, clamp(dir.z * 1.6, 0.0, 1.0));
    float tr = exp(-u_beta * 600.0);
    c = (c * tr + u_airlight * (1.0 - tr)) * u_gain;
    f_color = vec4(clamp(c, 0.0, 1.0), 1.0);
    f_id = 0;
}
